"""Red team, issue 14: what one excitation item costs the request path before any simulation.

DEFECT, fixed (availability, medium; operator token): ``check_submission_size`` (run on every
submission before anything else) and ``check_spec``'s size check call ``excitation_profile``
for each item only to learn its duration, and that first scales the multisine on a dense grid
of max(4001, multisine_s · f_max · 200) points × tones (``_multisine_scale``): 300 000 × 32
sine terms and ~0.4 GB for the largest spec the API accepts (multisine_s 30, f_max 50 Hz,
32 tones), 0.4-1.8 s of CPU per item. A 1000-item batch (the default max_batch, ~0.9 MB, under
max_request_bytes) keeps a request thread busy for minutes before it is refused by the total
run time. The duration does not depend on the multisine's scale (holds, ceil(multisine_s·rate)
samples, and the planned moves), so it can be computed without the grid.

The spy below counts the sine terms the real function evaluates; it changes nothing.
"""

from __future__ import annotations

import numpy as np
import pytest

import vsl.excitation as excitation
from vsl_lab.errors import Invalid
from vsl_lab.services.validation import check_submission_size
from vsl_lab.specs import ExcitationSpec

HEAVY = ExcitationSpec(multisine_s=30, f_min_hz=0.05, f_max_hz=50, tones=32,
                       stiffness_levels_n_per_m=[3900.0] * 8, moves_rad=[], rest_s=0,
                       v_max_rad_s=0.5)


def test_the_size_check_does_not_evaluate_millions_of_sines_per_item(monkeypatch):
    """Was a defect: ~1e7 sine terms per item just to learn its duration (bound here: 1e6); the 50
    items take ~15 s of one core before the 422 (measured, not asserted)."""
    terms = [0]
    real = excitation.multisine

    def spy(t, duration_s, freqs_hz, amplitudes):
        terms[0] += int(np.size(t)) * int(np.size(freqs_hz))
        return real(t, duration_s, freqs_hz, amplitudes)

    monkeypatch.setattr(excitation, "multisine", spy)
    with pytest.raises(Invalid):  # 8 × 30 s of multisine per item: 50 items exceed 7200 s
        check_submission_size([HEAVY] * 50)
    per_item = terms[0] / 50
    assert per_item <= 1e6, f"{per_item:.3g} sine terms per item"
