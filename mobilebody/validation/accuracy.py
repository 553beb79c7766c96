"""Accuracy of both kinematic models against the synthetic lab's truth, output by output, beside the constant.

Every figure is a mean over legs of a per-leg RMS error against the bone truth; the constant baseline is what
outputting the best constant scores — the truth's own standard deviation over the walk.  For the knee's
secondary angles the outputs' and the errors' standard deviations are kept too: a model that outputs a constant
has an output SD of 0 and an error SD equal to the truth's.

``python -m mobilebody.validation.accuracy 300 320`` prints the table and the issue-21 criteria for seeds
300–319 (about 2 s per subject).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Iterable
from dataclasses import dataclass, replace

import numpy as np

from ..kinematics import PigParameters, calibrate, plug_in_gait
from ..kinematics.footup import footup
from ..kinematics.frames import rotation_angle
from ..synthetic import generate
from ..trial import Trial

__all__ = ["AccuracyRow", "ModelAccuracy", "model_accuracy", "ANGLE_COMPONENTS"]

MEDIAL_MARKERS = ("LKNM", "RKNM", "LMMA", "RMMA")
JOINTS = ("Hip", "Knee", "Ankle", "FootProgress")
ANGLE_COMPONENTS = {"Hip": ("flexion", "ab/adduction", "rotation"),
                    "Knee": ("flexion", "ab/adduction", "rotation"),
                    "Ankle": ("dorsiflexion", "inversion", "rotation"),
                    "FootProgress": ("tilt", "obliquity", "progression")}
#: segment → (truth key, frame name shared by both models): the TI convention is Vicon's torsioned tibia
SEGMENTS = {"femur": ("R_femur", "femur"), "tibia (TI, torsioned)": ("R_tibia_torsioned", "tibia"),
            "foot": ("R_foot", "foot")}


@dataclass(frozen=True)
class AccuracyRow:
    """One output: mean over legs of the per-leg RMS error (degrees, or mm for a joint centre)."""

    quantity: str
    pig: float
    mobilebody: float
    constant: float          #: NaN where no constant output applies (joint centres, segment orientations)


@dataclass(frozen=True)
class ModelAccuracy:
    """The table, and the knee's secondary-angle spreads (deg; mean over legs)."""

    seeds: tuple[int, ...]
    legs: int
    rows: tuple[AccuracyRow, ...]
    #: (component, model) → (output SD, error SD, truth SD) for knee ab/adduction and rotation
    knee_spread: dict

    def row(self, quantity: str) -> AccuracyRow:
        return next(r for r in self.rows if r.quantity == quantity)

    def criteria(self) -> list[tuple[str, float, float, bool]]:
        """Issue 21's "done when" on this table: (criterion, MobileBody's figure, the bound, met)."""
        out = []

        def check(name, value, bound):
            out.append((name, float(value), float(bound), bool(value <= bound)))

        for joint in ("Hip", "Ankle", "FootProgress"):
            for component in ANGLE_COMPONENTS[joint]:
                r = self.row(f"{joint} {component}")
                check(f"{r.quantity} ≤ PiG + 0.5", r.mobilebody, r.pig + 0.5)
        r = self.row("Knee flexion")
        check("Knee flexion ≤ PiG + 0.3", r.mobilebody, r.pig + 0.3)
        for component, error_bound in (("ab/adduction", 1.0), ("rotation", 0.8)):
            r = self.row(f"Knee {component}")
            check(f"Knee {component} ≤ 0.6 × PiG", r.mobilebody, 0.6 * r.pig)
            output_sd, error_sd, truth_sd = self.knee_spread[(component, "MobileBody")]
            out.append((f"Knee {component} output SD ≥ 0.3 × truth SD", output_sd, 0.3 * truth_sd,
                        bool(output_sd >= 0.3 * truth_sd)))
            check(f"Knee {component} error SD ≤ {error_bound} × truth SD", error_sd, error_bound * truth_sd)
        r = self.row("hip centre (mm)")
        check("hip centre ≤ 0.8 × Davis", r.mobilebody, 0.8 * r.pig)
        r = self.row("tibia (TI, torsioned) orientation")
        check("tibia TI ≤ 0.8 × PiG", r.mobilebody, 0.8 * r.pig)
        r = self.row("femur orientation")
        check("femur ≤ PiG", r.mobilebody, r.pig)
        r = self.row("foot orientation")
        check("foot ≤ PiG + 0.5", r.mobilebody, r.pig + 0.5)
        return out

    def lines(self) -> list[str]:
        """The table and the criteria as text."""
        out = [f"seeds {self.seeds[0]}–{self.seeds[-1]} ({len(self.seeds)} subjects, {self.legs} legs), RMS vs truth",
               f"{'output':38s} {'Plug-in-Gait':>12s} {'MobileBody':>10s} {'constant':>9s}"]
        for r in self.rows:
            constant = "–" if np.isnan(r.constant) else f"{r.constant:.2f}"
            out.append(f"{r.quantity:38s} {r.pig:12.2f} {r.mobilebody:10.2f} {constant:>9s}")
        for (component, model), (output_sd, error_sd, truth_sd) in sorted(self.knee_spread.items()):
            out.append(f"knee {component:13s} {model:13s} output SD {output_sd:.2f}  error SD {error_sd:.2f}  "
                       f"truth SD {truth_sd:.2f}")
        for name, value, bound, met in self.criteria():
            out.append(f"{'met ' if met else 'FAIL'} {name}: {value:.2f} (bound {bound:.2f})")
        return out


def _wrapped_degrees(a: np.ndarray) -> np.ndarray:
    return (np.degrees(a) + 180.0) % 360.0 - 180.0


def without_markers(trial: Trial, labels: Iterable[str]) -> Trial:
    """The trial without the named markers (a lab that does not wear them)."""
    keep = [i for i, label in enumerate(trial.labels) if label not in set(labels)]
    return replace(trial, markers=trial.markers[:, keep], labels=tuple(trial.labels[i] for i in keep))


def model_accuracy(seeds: Iterable[int], strides: int = 4, sta_scale: float = 1.0, medial_in_walk: bool = False,
                   medial_in_static: bool = True, progress: Callable[[str], None] = lambda s: None,
                   **options) -> ModelAccuracy:
    """Plug-in-Gait and MobileBody (defaults, calibrated on the static) on seeded synthetic subjects.

    The walks carry the Plug-in-Gait marker set and the paper's tibia device; the medial knee and ankle markers
    only in the static, as most labs take them off for walking (``medial_in_walk`` keeps them on;
    ``medial_in_static=False`` is a lab without them).  ``options`` go to :func:`footup`."""
    seeds = tuple(seeds)
    errors: dict = {}
    spread: dict = {}

    def add(key, value):
        errors.setdefault(key, []).append(float(value))

    legs = 0
    for seed in seeds:
        progress(f"synthetic subject {seed}")
        session = generate(seed, strides=strides, sta_scale=sta_scale)
        truth = session.truth
        walk = session.walk if medial_in_walk else without_markers(session.walk, MEDIAL_MARKERS)
        static = session.static if medial_in_static else without_markers(session.static, MEDIAL_MARKERS)
        parameters = calibrate(static, PigParameters.from_subject(walk.subject))
        results = {"Plug-in-Gait": plug_in_gait(walk, parameters),
                   "MobileBody": footup(walk, parameters, static=static, **options)}
        for side in "LR":
            legs += 1
            for joint in JOINTS:
                true = truth[f"angle_{side}{joint}Angles"]
                for k, component in enumerate(ANGLE_COMPONENTS[joint]):
                    quantity = f"{joint} {component}"
                    add((quantity, "constant"), np.nanstd(np.degrees(true[:, k])))
                    for model, result in results.items():
                        error = _wrapped_degrees(result.angles[f"{side}{joint}Angles"][:, k] - true[:, k])
                        add((quantity, model), np.sqrt(np.nanmean(error ** 2)))
                        if joint == "Knee" and k > 0:
                            spread.setdefault((component, model), []).append(
                                (np.nanstd(np.degrees(result.angles[f"{side}KneeAngles"][:, k])), np.nanstd(error),
                                 np.nanstd(np.degrees(true[:, k]))))
            for model, result in results.items():
                miss = result.joint_centres[side + "HJC"] - truth[side + "HJC"]
                add(("hip centre (mm)", model), 1000 * np.sqrt(np.nanmean(np.sum(miss ** 2, axis=1))))
                for segment, (truth_key, frame) in SEGMENTS.items():
                    angle = np.degrees(rotation_angle(result.frames[f"{side} {frame}"], truth[f"{truth_key}_{side}"]))
                    add((f"{segment} orientation", model), np.sqrt(np.nanmean(angle ** 2)))
    quantities = [f"{j} {c}" for j in JOINTS for c in ANGLE_COMPONENTS[j]] + ["hip centre (mm)"] \
        + [f"{segment} orientation" for segment in SEGMENTS]
    rows = tuple(AccuracyRow(q, float(np.mean(errors[(q, "Plug-in-Gait")])), float(np.mean(errors[(q, "MobileBody")])),
                             float(np.mean(errors[(q, "constant")])) if (q, "constant") in errors else float("nan"))
                 for q in quantities)
    knee_spread = {key: tuple(float(x) for x in np.mean(values, axis=0)) for key, values in spread.items()}
    return ModelAccuracy(seeds, legs, rows, knee_spread)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("first", type=int, help="first seed")
    parser.add_argument("stop", type=int, help="one past the last seed")
    parser.add_argument("--strides", type=int, default=4)
    parser.add_argument("--sta-scale", type=float, default=1.0)
    parser.add_argument("--medial-in-walk", action="store_true", help="keep the medial markers on for the walk")
    parser.add_argument("--no-medial", action="store_true", help="no medial markers in the static either")
    args = parser.parse_args(argv)
    table = model_accuracy(range(args.first, args.stop), args.strides, args.sta_scale, args.medial_in_walk,
                           not args.no_medial,
                           progress=lambda s: print(s, file=sys.stderr))
    print("\n".join(table.lines()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
