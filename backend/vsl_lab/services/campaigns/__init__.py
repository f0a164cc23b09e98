"""Campaigns: an optimiser (Optuna) maps a trade-off by proposing specs, each gated by the
interlock and run as an ordinary queue item; see :mod:`.driver` for how it stays exact."""

from vsl_lab.services.campaigns.driver import CampaignDriver, Gate
from vsl_lab.services.campaigns.outcomes import feasible, front
from vsl_lab.services.campaigns.spec import CampaignSpec, check

__all__ = ["CampaignDriver", "CampaignSpec", "Gate", "check", "feasible", "front"]
