"""06 — The contact law identified from impact runs, checked on held-out ones (issue 23, item 4).

The paper states no contact parameters; ``vsl.contact.CONTACTS`` holds a calibration to its
prose. Here a rig with a hidden contact law — the defaults' stiffness ×1.3, exponent +0.1 and
restitution +0.1, for the rigid and the foam covering — strikes the head at 0.2 m/s (VSL) and
0.4 m/s (CSL), recorded through noisy sensors (``vsl.impact_sensors``). ``identify_contact``
fits the law from the default one; the law is then checked on two held-out impacts at 0.31 m/s
(VSL and CSL) by their peak force and HIC15, beside the default law. A fit with the exponent
held at a wrong value shows what the lack-of-fit verdict says of a law of the wrong form.

    python experiments/06_contact_identification.py [--out DIR]

It writes ``contact_identification.md`` (the tables quoted in ``docs/paper-reproduction.md``)
to DIR.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace
from pathlib import Path

from vsl.contact import CONTACTS, ContactLaw
from vsl.contact_holdout import ContactHoldout, check_contact_holdout
from vsl.identify_contact import CONTACT_CHANNELS, ContactIdentification, identify_contact
from vsl.impact import ImpactExperiment, ImpactResult, simulate_impact
from vsl.impact_sensors import measure_impact

FIT_RUNS = ((0.2, "VSL", 1), (0.4, "CSL", 2))
"""(impact speed [m/s], link mode, seed) of the impacts the law is fitted to."""
HELD_OUT = ((0.31, "VSL", 3), (0.31, "CSL", 4))
"""... and of the held-out impacts (the paper's speed)."""
WRONG_EXPONENT = {"rigid": 1.0, "foam": 1.5}
"""The exponent held in the wrong-form fit (the other covering's)."""


def hidden(covering: str) -> ContactLaw:
    law = CONTACTS[covering]
    return replace(law, stiffness=1.3 * law.stiffness, exponent=law.exponent + 0.1,
                   restitution=law.restitution + 0.1)


def impact(covering: str, speed: float, mode: str, seed: int) -> ImpactResult:
    exp = ImpactExperiment(link_mode=mode, covering=covering, impact_speed_m_s=speed,  # type: ignore[arg-type]
                           contact=hidden(covering), seed=seed,
                           force_threshold_n=2.0 if covering == "foam" else 5.0)
    return measure_impact(simulate_impact(exp), seed=1000 + seed)


def law_table(covering: str, res: ContactIdentification) -> list[str]:
    truth, start = hidden(covering), CONTACTS[covering]
    rows = ["| covering | parameter | default | hidden truth | estimate ± stderr | "
            "(estimate − truth)/stderr |", "|---|---|---|---|---|---|"]
    for name in res.fit:
        t = getattr(truth, name)
        rows.append(f"| {covering} | {name} | {getattr(start, name):.5g} | {t:.5g} | "
                    f"{res.estimates[name]:.5g} ± {res.stderr[name]:.2g} | "
                    f"{(res.estimates[name] - t) / res.stderr[name]:+.2f} |")
    return rows


def residual_row(covering: str, label: str, res: ContactIdentification) -> str:
    cells = " | ".join(f"{res.noise_ratio[c]:.2f}" for c in CONTACT_CHANNELS)
    return (f"| {covering} | {label} | {cells} | "
            f"{'YES' if res.lack_of_fit else 'no'} |")


def holdout_rows(covering: str, fitted: ContactHoldout, default: ContactHoldout) -> list[str]:
    rows = []
    for (speed, mode, _), imp, dflt in zip(HELD_OUT, fitted.impacts, default.impacts,
                                           strict=True):
        for name in ("peak_force_n", "hic15"):
            f, d = imp[name], dflt[name]
            rows.append(f"| {covering} | {mode} {speed:g} m/s | {name} | {f.recorded:.4g} | "
                        f"{f.predicted:.4g} ({f.ratio:.2f} σ) | {d.predicted:.4g} "
                        f"({d.ratio:.0f} σ) |")
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path(__file__).parent / "out")
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    laws, residuals, held = [], [], []
    for covering in ("rigid", "foam"):
        runs = [impact(covering, v, m, s) for v, m, s in FIT_RUNS]
        t0 = time.perf_counter()
        res = identify_contact(runs, covering)
        seconds = time.perf_counter() - t0
        print(res.summary())
        print(f"(fitted in {seconds:.1f} s)\n")
        wrong = identify_contact(runs, covering, fit=("stiffness", "restitution"),
                                 start=replace(CONTACTS[covering],
                                               exponent=WRONG_EXPONENT[covering]))
        out = [impact(covering, v, m, s) for v, m, s in HELD_OUT]
        fitted, default = check_contact_holdout(out, res), check_contact_holdout(
            out, CONTACTS[covering])
        laws += [*law_table(covering, res), ""]
        residuals += [residual_row(covering, "fitted law", res),
                      residual_row(covering, f"exponent held at {WRONG_EXPONENT[covering]:g}",
                                   wrong)]
        held += holdout_rows(covering, fitted, default)
    channels = " | ".join(CONTACT_CHANNELS)
    text = "\n".join(
        ["## The hidden law and its estimates", "", *laws,
         "## Residual RMS ÷ stated noise, and the verdict", "",
         f"| covering | fit | {channels} | lack of fit |",
         "|---|---|" + "---|" * len(CONTACT_CHANNELS) + "---|", *residuals, "",
         "## Held-out impacts: recorded, predicted by the fitted and by the default law", "",
         "| covering | impact | figure | recorded | fitted law (miss in σ) "
         "| default law (miss in σ) |",
         "|---|---|---|---|---|---|", *held, ""])
    print(text)
    (args.out / "contact_identification.md").write_text(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
