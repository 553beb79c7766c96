"""Clinical scores (GVS, GPS, MAP after Baker et al. 2009), normative data files and spatio-temporal parameters.

References: a hand-computed fixture (constant offsets to the normative mean give GVS = |offset| exactly), a
second implementation in plain Python loops, and the synthetic lab's true stride time and speed on unseen seeds.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from mobilebody.errors import InputFileError
from mobilebody.io.normative import (
    BUNDLED_NORMATIVE,
    NORMATIVE_ANGLES,
    Normative,
    bundled_normative,
    read_normative,
    write_normative,
)
from mobilebody.kinematics.scores import (
    GPS_VARIABLES,
    PELVIC_VARIABLES,
    gait_scores,
    variable_curves,
)
from mobilebody.preprocess.gait import gait_events, spatiotemporal
from mobilebody.synthetic.lab import generate
from mobilebody.synthetic.normative import synthetic_normative


def _normative(rng) -> Normative:
    x = np.linspace(0.0, 2 * np.pi, 101)
    mean = {a: np.radians(np.stack([10 * np.sin(x + k) + 3 * k for k in range(3)], axis=1)) for a in NORMATIVE_ANGLES}
    sd = {a: np.full((101, 3), np.radians(2.0)) for a in NORMATIVE_ANGLES}
    return Normative("fixture", "test", "none", mean, sd)


def _reference(normative) -> np.ndarray:
    return np.stack([normative.variable(a, c)[0] for _, a, c in GPS_VARIABLES], axis=-1)


def test_constant_offsets_give_the_hand_computed_gvs_map_and_gps():
    rng = np.random.default_rng(0)
    normative = _normative(rng)
    reference = _reference(normative)
    offsets = {"L": np.radians([[1, -2, 3, 4, -5, 6, 7, -8, 9], [3, -2, 1, 0, -5, 2, 5, -8, 1]]),
               "R": np.radians([[2, 2, 2, -1, 1, -1, 3, 3, -3]])}
    curves = {s: reference[None] + offsets[s][:, None, :] for s in "LR"}
    scores = gait_scores(curves, normative)
    # by hand: each cycle's GVS is |offset|; the MAP the mean over cycles; GPS the RMS of the MAP
    deg = math.radians(1.0)
    map_left = [(1 + 3) / 2, 2, (3 + 1) / 2, (4 + 0) / 2, 5, (6 + 2) / 2, (7 + 5) / 2, 8, (9 + 1) / 2]
    map_right = [2, 2, 2, 1, 1, 1, 3, 3, 3]
    np.testing.assert_allclose(scores.gvs["L"], np.abs(offsets["L"]), rtol=0, atol=1e-12)
    np.testing.assert_allclose(scores.map["L"], np.radians(map_left), rtol=0, atol=1e-12)
    np.testing.assert_allclose(scores.map["R"], np.radians(map_right), rtol=0, atol=1e-12)
    gps_left = math.sqrt(sum(v * v for v in map_left) / 9) * deg
    gps_right = math.sqrt(sum(v * v for v in map_right) / 9) * deg
    overall = math.sqrt((sum(v * v for v in map_left) + sum(v * v for v in map_right[3:])) / 15) * deg
    assert scores.gps["L"] == pytest.approx(gps_left, abs=1e-12)
    assert scores.gps["R"] == pytest.approx(gps_right, abs=1e-12)
    assert scores.overall_gps == pytest.approx(overall, abs=1e-12)
    # the fifteen of the overall GPS: pelvis once, from the left
    fifteen = scores.overall_variables()
    assert len(fifteen) == 15 and [n for s, n, _ in fifteen if s == "R"] == [
        n for n, _, _ in GPS_VARIABLES if n not in PELVIC_VARIABLES]


def _loop_scores(curves, reference):
    """A second implementation in plain Python: Baker's definitions, point by point."""
    out = {}
    for side in "LR":
        cycles = curves[side].tolist()
        gvs = []
        for cycle in cycles:
            row = []
            for v in range(9):
                total = sum((cycle[p][v] - reference[p][v]) ** 2 for p in range(0, 101, 2))
                row.append(math.sqrt(total / 51))
            gvs.append(row)
        mapped = [sum(g[v] for g in gvs) / len(gvs) for v in range(9)]
        out[side] = (gvs, mapped, math.sqrt(sum(m * m for m in mapped) / 9))
    fifteen = out["L"][1] + [m for v, m in enumerate(out["R"][1]) if GPS_VARIABLES[v][0] not in PELVIC_VARIABLES]
    return out, math.sqrt(sum(m * m for m in fifteen) / 15)


def test_scores_equal_a_loop_implementation_on_random_curves():
    rng = np.random.default_rng(7)
    normative = _normative(rng)
    reference = _reference(normative)
    curves = {s: reference[None] + np.radians(rng.normal(0, 6, (n, 101, 9))) for s, n in (("L", 4), ("R", 3))}
    scores = gait_scores(curves, normative)
    expected, overall = _loop_scores(curves, reference.tolist())
    for side in "LR":
        gvs, mapped, gps = expected[side]
        np.testing.assert_allclose(scores.gvs[side], gvs, rtol=0, atol=1e-9)
        np.testing.assert_allclose(scores.map[side], mapped, rtol=0, atol=1e-9)
        assert scores.gps[side] == pytest.approx(gps, abs=1e-9)
    assert scores.overall_gps == pytest.approx(overall, abs=1e-9)
    # pyCGM2's variant (the mean of a cycle's GVS) is lower whenever the GVS differ: RMS >= mean
    pycgm2 = scores.gvs["L"].mean(axis=1)
    assert np.all(scores.cycle_gps["L"] > pycgm2)


def test_a_cycle_missing_a_variable_leaves_it_out_of_that_variables_map_value():
    rng = np.random.default_rng(3)
    normative = _normative(rng)
    reference = _reference(normative)
    curves = {"L": reference[None] + np.radians(np.array([1.0, 3.0]))[:, None, None] * np.ones((2, 101, 9)),
              "R": reference[None] + np.radians(1.0)}
    curves["L"][1, 40, 6] = np.nan          # the second cycle's knee flexion has a gap
    scores = gait_scores(curves, normative)
    assert scores.map["L"][6] == pytest.approx(np.radians(1.0), abs=1e-12)
    assert scores.map["L"][0] == pytest.approx(np.radians(2.0), abs=1e-12)
    assert np.isnan(scores.cycle_gps["L"][1]) and np.isfinite(scores.gps["L"])


def test_no_cycles_on_a_side_give_nan_scores_without_warnings():
    normative = _normative(np.random.default_rng(0))
    reference = _reference(normative)
    scores = gait_scores({"L": reference[None], "R": np.zeros((0, 101, 9))}, normative)
    assert scores.gps["L"] == 0.0 and np.isnan(scores.gps["R"]) and np.isnan(scores.overall_gps)


def test_variable_curves_pick_baker_s_nine_components():
    t = np.arange(301)
    angles = {f"{s}{a}": np.stack([t + 1000 * k + (s == "R") * 0.5 for k in range(3)], axis=1).astype(float)
              for s in "LR" for a in NORMATIVE_ANGLES}
    curves = variable_curves(angles, {"L": [(0, 100)], "R": [(100, 200), (200, 300)]})
    assert curves["L"].shape == (1, 101, 9) and curves["R"].shape == (2, 101, 9)
    # knee flexion is X (component 0), foot progression Z (component 2)
    assert curves["L"][0, 0, 6] == 0.0 and curves["L"][0, 0, 8] == 2000.0
    assert curves["R"][1, 100, 8] == pytest.approx(2300.5)


def test_normative_files_round_trip_and_51_points_keep_their_values(tmp_path):
    normative = _normative(np.random.default_rng(0))
    path = write_normative(tmp_path / "n.json", normative)
    back = read_normative(path)
    for a in NORMATIVE_ANGLES:
        np.testing.assert_allclose(back.mean[a], normative.mean[a], atol=np.radians(1e-6))
    # a CSV of every other point (51, Baker's GPS points) gives the same GPS points
    header = ["percent"] + [f"{a}_{x}_{stat}" for a in NORMATIVE_ANGLES for x in "XYZ" for stat in ("mean", "sd")]
    rows = []
    for p in range(0, 101, 2):
        row = [str(p)]
        for a in NORMATIVE_ANGLES:
            for k in range(3):
                row += [repr(float(np.degrees(normative.mean[a][p, k]))), repr(float(np.degrees(normative.sd[a][p, k])))]
        rows.append(",".join(row))
    csv_path = tmp_path / "n.csv"
    csv_path.write_text("# name: fifty-one\n# licence: test\n" + ",".join(header) + "\n" + "\n".join(rows) + "\n")
    from_csv = read_normative(csv_path)
    assert from_csv.name == "fifty-one"
    for a in NORMATIVE_ANGLES:
        np.testing.assert_allclose(from_csv.mean[a][::2], normative.mean[a][::2], atol=1e-12)


def test_bad_normative_files_name_the_file_and_the_problem(tmp_path):
    document = json.loads(BUNDLED_NORMATIVE.read_text())
    del document["curves"]["KneeAngles"]
    path = tmp_path / "no-knee.json"
    path.write_text(json.dumps(document))
    with pytest.raises(InputFileError, match=r"no-knee\.json.*KneeAngles"):
        read_normative(path)
    document = json.loads(BUNDLED_NORMATIVE.read_text())
    document["curves"]["HipAngles"]["mean"] = document["curves"]["HipAngles"]["mean"][:40]
    path.write_text(json.dumps(document))
    with pytest.raises(InputFileError, match=r"HipAngles.*51 or 101"):
        read_normative(path)
    document["units"] = "rad"
    path.write_text(json.dumps(document))
    with pytest.raises(InputFileError, match="units"):
        read_normative(path)
    with pytest.raises(InputFileError, match="not found"):
        read_normative(tmp_path / "missing.csv")


def test_the_bundled_normative_data_are_the_generator_s_output():
    bundled, generated = bundled_normative(), synthetic_normative()
    assert bundled.name == generated.name and "BSD" in bundled.licence
    for a in NORMATIVE_ANGLES:
        np.testing.assert_allclose(bundled.mean[a], generated.mean[a], atol=np.radians(2e-6))
        np.testing.assert_allclose(bundled.sd[a], generated.sd[a], atol=np.radians(2e-6))


@pytest.mark.parametrize("seed", [430, 431, 432])
def test_spatiotemporal_parameters_equal_the_synthetic_truth(seed):
    """Unseen seeds: cadence within 0.5 steps/min and stride length within 1 cm of the truth (the issue's bounds),
    from the measured walk (noise and soft-tissue artefact on the heel markers).  Measured on seeds 430-439:
    errors at most 0.14 steps/min and 0.42 mm; the prior alone (the population's mean) is off by 3.6 steps/min
    and 100 mm RMS."""
    session = generate(seed, strides=6)
    truth_cadence = 120.0 / session.settings["stride_time"]
    truth_stride = session.settings["speed"] * session.settings["stride_time"]
    events = gait_events(session.walk)
    for side in "LR":
        st = spatiotemporal(session.walk, events, side)
        assert st.cycles >= 4
        assert abs(st.cadence - truth_cadence) < 0.5, (side, st.cadence, truth_cadence)
        assert abs(st.stride_length - truth_stride) < 0.01, (side, st.stride_length, truth_stride)
        assert abs(st.speed - session.settings["speed"]) < 0.01
        assert st.step_length + spatiotemporal(session.walk, events, "R" if side == "L" else "L").step_length \
            == pytest.approx(truth_stride, abs=0.02)
        # the lab's stance is 62 % of the cycle, double support twice its 12 % overlap
        assert st.stance_percent == pytest.approx(62.0, abs=1.5)
        assert st.double_support_percent == pytest.approx(24.0, abs=3.0)
