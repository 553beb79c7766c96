"""Write ``thelen_reference.npz``: OpenSim 4.6's own Thelen2003Muscle numbers for the 92 muscles of Gait2392.

The fixture of ``tests/test_thelen.py`` (``mobilebody.model.muscles.thelen`` against OpenSim).  Reads only
``../Gait2392_Simbody/subject01_simbody.osim`` (paths relative to this script, so it runs from a fresh clone) and
needs the ``opensim`` Python package (4.6, the ``dev`` extra).  Runs in about 10 s; the file is ~0.5 MB.

Contents (M = 92 muscles in model order, P = 21 poses, S = 3 speed sets, A = 3 activations; SI units):

* ``muscle_names`` (M,); ``xml_tags`` (K,) and ``xml_values`` (M, K): every numeric scalar child of each
  ``<Thelen2003Muscle>`` element as written in the file (ElementTree; NaN where a muscle lacks the tag), the input of
  ``thelen_parameters``; ``osim_<field>`` (M,): the value OpenSim itself uses for each ``ThelenParameters`` field
  (its getters after ``initSystem``, so the defaults of tags the file leaves out), plus ``osim_minimum_fiber_length``.
* ``coordinate_names`` (23,); ``q`` (P, 23): the default pose, then 20 poses drawn uniformly inside each
  coordinate's range (``numpy.random.default_rng(7)``); ``qdot`` (P, S, 23): speed set 0 is zero, sets 1 and 2 are
  uniform in ±1 and ±4 (rad/s or m/s).
* Rigid tendon, per (P, S, M): ``mt_length`` and ``mt_speed`` (the path's length and lengthening speed) and
  ``so_active_force`` = ``Thelen2003Muscle.calcInextensibleTendonActiveFiberForce(state, 1.0)``, the force per unit
  activation that StaticOptimization (``use_muscle_physiology = true``) multiplies its activations by.
* The passive term of static optimisation, per (P, S, nu): ``udot_so_zero`` = the generalised accelerations with every
  muscle's actuation overridden to 0 N (what StaticOptimizationTarget does at zero activation: its constant
  vector), ``udot_muscles_off`` = the same with every muscle switched off (``appliesForce`` false) and
  ``udot_muscles_on`` = with the muscles computing their own force (default fiber state, activation 1), to show the
  comparison can fail.  Equal first two ⇒ StaticOptimization applies no passive fibre force.
* Curves at the default pose, zero speed:
  ``curve_norm_fiber_length`` (L,) set as the fibre-length state (× optimal fibre length) → ``curve_fiber_length``,
  ``curve_pennation_angle``, ``curve_fal``, ``curve_fpe`` (L, M) from the muscle's getters (OpenSim clamps the
  fibre length at its minimum); ``curve_tendon_strain`` (E,) imposed through the fibre length (NaN where the path is
  too short) → ``curve_tendon_force`` (E, M), N; and for activations ``activations`` (A,) at those states,
  ``curve_fv`` and ``curve_norm_fiber_velocity`` (A, E, M): OpenSim's force-velocity multiplier from the force
  balance and the normalised fibre velocity its Thelen curve gives for it (the forward curve).
  ``fvinv_norm_fiber_velocity`` (V,) → ``fvinv_force`` (A, V, M) =
  ``calcActiveFiberForceAlongTendon(a, optimal_fiber_length, v · optimal_fiber_length · vmax)``, N (the inverse).
* Elastic-tendon equilibrium, zero speeds, per (A, P, M) after ``model.equilibrateMuscles(state)``:
  ``eq_fiber_length``, ``eq_pennation_angle``, ``eq_tendon_force``, ``eq_active_fiber_force``,
  ``eq_passive_fiber_force`` and ``eq_status`` (0 converged, 1 fibre left at its minimum length (OpenSim's
  "at its minimum fiber length" warning), 2 OpenSim raised MuscleCannotEquilibrate; values NaN).
* ``opensim_version``, ``source`` (the model path), ``script``.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import opensim as osim

HERE = Path(__file__).resolve().parent
MODEL = HERE.parent / "Gait2392_Simbody" / "subject01_simbody.osim"
OUT = HERE / "thelen_reference.npz"

SEED = 7
N_RANDOM_POSES = 20
SPEED_SCALES = (0.0, 1.0, 4.0)                       # speed set s: uniform in ±scale (rad/s or m/s)
ACTIVATIONS = np.array([0.05, 0.3, 1.0])
NORM_FIBER_LENGTHS = np.linspace(0.3, 1.9, 33)
TENDON_STRAINS = np.linspace(-0.01, 0.07, 17)
NORM_FIBER_VELOCITIES = np.linspace(-1.3, 1.3, 27)
#: ThelenParameters fields and the OpenSim getters that give their values
FIELDS = ("max_isometric_force", "optimal_fiber_length", "tendon_slack_length", "pennation_angle_at_optimal",
          "max_contraction_velocity", "FmaxTendonStrain", "FmaxMuscleStrain", "KshapeActive", "KshapePassive",
          "Af", "Flen", "fv_linear_extrap_threshold", "maximum_pennation_angle", "minimum_activation")


def xml_parameters(path: Path) -> tuple[list[str], list[str], np.ndarray]:
    """Names, numeric scalar tags and their values (M, K) of every <Thelen2003Muscle> in the file."""
    rows = []
    for element in ET.parse(path).getroot().iter("Thelen2003Muscle"):
        row = {}
        for child in element:
            if len(child) == 0 and child.text is not None:
                try:
                    row[child.tag] = float(child.text)
                except ValueError:      # booleans such as <appliesForce>true</appliesForce>
                    pass
        rows.append((element.get("name"), row))
    tags = sorted({tag for _, row in rows for tag in row})
    values = np.array([[row.get(tag, np.nan) for tag in tags] for _, row in rows])
    return [name for name, _ in rows], tags, values


def main() -> None:
    osim.Logger.setLevelString("error")              # the missing bone meshes are irrelevant here
    model = osim.Model(str(MODEL))
    state = model.initSystem()
    muscles = [osim.Thelen2003Muscle.safeDownCast(model.getMuscles().get(i))
               for i in range(model.getMuscles().getSize())]
    coords = [model.getCoordinateSet().get(i) for i in range(model.getCoordinateSet().getSize())]
    M, nq = len(muscles), len(coords)
    names, tags, values = xml_parameters(MODEL)
    assert names == [m.getName() for m in muscles], "XML order differs from the model's muscle order"

    out: dict[str, np.ndarray] = {"muscle_names": np.array(names), "xml_tags": np.array(tags), "xml_values": values,
                                  "coordinate_names": np.array([c.getName() for c in coords]),
                                  "activations": ACTIVATIONS, "opensim_version": np.array(osim.__version__),
                                  "source": np.array("data/opensim-models/Gait2392_Simbody/subject01_simbody.osim"),
                                  "script": np.array("data/opensim-models/reference/make_thelen_reference.py")}
    for field in FIELDS:
        out[f"osim_{field}"] = np.array([getattr(m, f"get_{field}")() for m in muscles])
    out["osim_minimum_fiber_length"] = np.array([m.getMinimumFiberLength() for m in muscles])

    # poses and speeds
    rng = np.random.default_rng(SEED)
    lo = np.array([c.getRangeMin() for c in coords])
    hi = np.array([c.getRangeMax() for c in coords])
    default = np.array([c.getValue(state) for c in coords])
    q = np.vstack([default, rng.uniform(lo, hi, (N_RANDOM_POSES, nq))])
    P = len(q)
    qdot = np.stack([rng.uniform(-1.0, 1.0, (P, nq)) * scale for scale in SPEED_SCALES], axis=1)
    out["q"], out["qdot"] = q, qdot

    def set_pose(qp, up):
        for c, value, speed in zip(coords, qp, up):
            c.setValue(state, float(value), False)
            c.setSpeedValue(state, float(speed))
        model.assemble(state)      # no-op for this unconstrained model; keeps the state consistent

    # rigid tendon and the passive term of static optimisation
    S = len(SPEED_SCALES)
    nu = state.getNU()
    lmt, vmt, f_so = (np.empty((P, S, M)) for _ in range(3))
    udot_zero, udot_off, udot_on = (np.empty((P, S, nu)) for _ in range(3))
    for p in range(P):
        for s in range(S):
            set_pose(q[p], qdot[p, s])
            for m in muscles:
                m.setActivation(state, 1.0)
                m.setFiberLength(state, m.getOptimalFiberLength())
            model.realizeVelocity(state)
            lmt[p, s] = [m.getLength(state) for m in muscles]
            vmt[p, s] = [m.getLengtheningSpeed(state) for m in muscles]
            f_so[p, s] = [m.calcInextensibleTendonActiveFiberForce(state, 1.0) for m in muscles]
            model.realizeAcceleration(state)
            udot_on[p, s] = state.getUDot().to_numpy()
            for m in muscles:
                m.overrideActuation(state, True)
                m.setOverrideActuation(state, 0.0)
            model.realizeAcceleration(state)
            udot_zero[p, s] = state.getUDot().to_numpy()
            for m in muscles:
                m.overrideActuation(state, False)
                m.setAppliesForce(state, False)
            model.realizeAcceleration(state)
            udot_off[p, s] = state.getUDot().to_numpy()
            for m in muscles:
                m.setAppliesForce(state, True)
    out |= {"mt_length": lmt, "mt_speed": vmt, "so_active_force": f_so,
            "udot_so_zero": udot_zero, "udot_muscles_off": udot_off, "udot_muscles_on": udot_on}

    # curves at the default pose, zero speed
    set_pose(q[0], np.zeros(nq))
    model.realizeVelocity(state)
    lopt = out["osim_optimal_fiber_length"]
    L, E, A, V = len(NORM_FIBER_LENGTHS), len(TENDON_STRAINS), len(ACTIVATIONS), len(NORM_FIBER_VELOCITIES)
    lce, phi, fal, fpe = (np.empty((L, M)) for _ in range(4))
    for i, norm_length in enumerate(NORM_FIBER_LENGTHS):
        for m in muscles:
            m.setActivation(state, 1.0)
            m.setFiberLength(state, norm_length * m.getOptimalFiberLength())
        model.realizeVelocity(state)
        lce[i] = [m.getFiberLength(state) for m in muscles]
        phi[i] = [m.getPennationAngle(state) for m in muscles]
        fal[i] = [m.getActiveForceLengthMultiplier(state) for m in muscles]
        fpe[i] = [m.getPassiveForceMultiplier(state) for m in muscles]
    out |= {"curve_norm_fiber_length": NORM_FIBER_LENGTHS, "curve_fiber_length": lce,
            "curve_pennation_angle": phi, "curve_fal": fal, "curve_fpe": fpe}

    # tendon strain imposed through the fibre length: l_fibre cos(phi) = l_MT - l_slack (1 + strain)
    lmt0 = lmt[0, 0]
    tsl = out["osim_tendon_slack_length"]
    h = lopt * np.sin(out["osim_pennation_angle_at_optimal"])
    along = lmt0[None, :] - tsl[None, :] * (1.0 + TENDON_STRAINS[:, None])
    valid = along > out["osim_minimum_fiber_length"] * np.cos(out["osim_maximum_pennation_angle"]) + 1e-6
    lce_for_strain = np.where(valid, np.sqrt(h ** 2 + np.where(valid, along, 0.0) ** 2), np.nan)
    f_t = np.full((E, M), np.nan)
    fv, dlce_n = np.full((A, E, M), np.nan), np.full((A, E, M), np.nan)
    for j in range(E):
        for k, a in enumerate(ACTIVATIONS):
            for i, m in enumerate(muscles):
                m.setActivation(state, float(a))
                m.setFiberLength(state, float(lce_for_strain[j, i]) if valid[j, i] else m.getOptimalFiberLength())
            model.realizeVelocity(state)
            for i, m in enumerate(muscles):
                if valid[j, i]:
                    f_t[j, i] = m.getTendonForce(state)
                    fv[k, j, i] = m.getForceVelocityMultiplier(state)
                    dlce_n[k, j, i] = m.getNormalizedFiberVelocity(state)
    out |= {"curve_tendon_strain": TENDON_STRAINS, "curve_tendon_force": f_t, "curve_fv": fv,
            "curve_norm_fiber_velocity": dlce_n}

    f_inv = np.empty((A, V, M))
    for k, a in enumerate(ACTIVATIONS):
        for v, norm_speed in enumerate(NORM_FIBER_VELOCITIES):
            f_inv[k, v] = [m.calcActiveFiberForceAlongTendon(float(a), m.getOptimalFiberLength(),
                                                             norm_speed * m.getOptimalFiberLength()
                                                             * m.getMaxContractionVelocity()) for m in muscles]
    out |= {"fvinv_norm_fiber_velocity": NORM_FIBER_VELOCITIES, "fvinv_force": f_inv}

    # elastic-tendon static equilibrium
    keys = ("fiber_length", "pennation_angle", "tendon_force", "active_fiber_force", "passive_fiber_force")
    eq = {key: np.full((A, P, M), np.nan) for key in keys}
    status = np.zeros((A, P, M), dtype=np.int8)
    lmin = out["osim_minimum_fiber_length"]
    for k, a in enumerate(ACTIVATIONS):
        for p in range(P):
            set_pose(q[p], np.zeros(nq))
            for m in muscles:
                m.setActivation(state, float(a))
                m.setFiberLength(state, m.getOptimalFiberLength())
            try:
                model.equilibrateMuscles(state)
            except Exception:       # noqa: BLE001 -- some muscle failed; find which, one at a time below
                for i, m in enumerate(muscles):
                    try:
                        m.computeInitialFiberEquilibrium(state)
                    except Exception:       # noqa: BLE001 -- OpenSim's MuscleCannotEquilibrate
                        status[k, p, i] = 2
            model.realizeDynamics(state)
            for i, m in enumerate(muscles):
                if status[k, p, i] == 2:
                    continue
                eq["fiber_length"][k, p, i] = m.getFiberLength(state)
                eq["pennation_angle"][k, p, i] = m.getPennationAngle(state)
                eq["tendon_force"][k, p, i] = m.getTendonForce(state)
                eq["active_fiber_force"][k, p, i] = m.getActiveFiberForce(state)
                eq["passive_fiber_force"][k, p, i] = m.getPassiveFiberForce(state)
                if m.getFiberLength(state) <= lmin[i]:
                    status[k, p, i] = 1
    out |= {f"eq_{key}": value for key, value in eq.items()}
    out["eq_status"] = status

    np.savez_compressed(OUT, **out)
    print(f"{OUT.name}: {OUT.stat().st_size / 1e6:.2f} MB; equilibrium status counts (0/1/2): "
          f"{np.bincount(status.ravel(), minlength=3)}")


if __name__ == "__main__":
    main()
