"""``mobilebody.model.muscles.thelen`` against OpenSim 4.6's own Thelen2003Muscle numbers for Gait2392's 92 muscles.

The fixture, ``thelen_reference.npz``, is written by ``data/opensim-models/reference/make_thelen_reference.py``
(its docstring explains every array).  Each tolerance below is the largest error seen, rounded up, with its cause:
closed-form formulas agree with OpenSim to round-off; OpenSim's force-velocity inverse is a Newton iteration
(converged well past its 1e-6 tolerance); its elastic-tendon equilibrium stops at a force balance of
1e-8 · max_isometric_force, which sets the equilibrium tolerances.
"""

from __future__ import annotations

from dataclasses import replace
from math import acos
from pathlib import Path

import numpy as np
import pytest

from mobilebody.io.osim import read_osim
from mobilebody.model.muscles.thelen import (
    THELEN_DEFAULTS,
    active_force_length,
    equilibrium,
    force_velocity,
    force_velocity_inverse,
    passive_force_length,
    pennation_angle,
    rigid_tendon_active_force,
    rigid_tendon_passive_force,
    tendon_force_length,
    thelen_parameters,
)

ROOT = Path(__file__).parents[1]
FIXTURE = ROOT / "data/opensim-models/reference/thelen_reference.npz"
MODEL = ROOT / "data/opensim-models/Gait2392_Simbody/subject01_simbody.osim"
FIELDS = ("max_isometric_force", "optimal_fiber_length", "tendon_slack_length", "pennation_angle_at_optimal",
          "max_contraction_velocity", "FmaxTendonStrain", "FmaxMuscleStrain", "KshapeActive", "KshapePassive",
          "Af", "Flen", "fv_linear_extrap_threshold", "maximum_pennation_angle", "minimum_activation")
#: OpenSim's balance tolerance in its equilibrium (Thelen2003Muscle::computeInitialFiberEquilibrium), / F_iso
OPENSIM_EQUILIBRIUM_TOLERANCE = 1e-8


@pytest.fixture(scope="module")
def ref():
    with np.load(FIXTURE) as data:
        return {key: data[key] for key in data.files}


@pytest.fixture(scope="module")
def muscles():
    return read_osim(MODEL).muscles


@pytest.fixture(scope="module")
def params(muscles):
    return thelen_parameters(muscles)


# --- parameters --------------------------------------------------------------------------------------------------

def test_the_reader_gives_the_fixture_inputs(ref, muscles):
    assert tuple(m.name for m in muscles) == tuple(ref["muscle_names"])
    for k, tag in enumerate(ref["xml_tags"]):
        np.testing.assert_array_equal([m.properties[str(tag)] for m in muscles], ref["xml_values"][:, k])


def test_parameters_are_opensims(ref, params):
    assert params.names == tuple(ref["muscle_names"])
    # the model leaves out maximum_pennation_angle, minimum_activation and fv_linear_extrap_threshold: defaults
    assert {"maximum_pennation_angle", "minimum_activation", "fv_linear_extrap_threshold"}.isdisjoint(ref["xml_tags"])
    for field in FIELDS:
        np.testing.assert_array_equal(getattr(params, field), ref[f"osim_{field}"], err_msg=field)
    # max error 0 m
    np.testing.assert_allclose(params.minimum_fiber_length, ref["osim_minimum_fiber_length"], rtol=1e-15, atol=0)


def test_left_out_properties_take_opensims_defaults(muscles):
    kept = {"max_isometric_force": 500.0, "optimal_fiber_length": 0.1, "tendon_slack_length": 0.2}
    bare = thelen_parameters([replace(muscles[0], properties=kept)])
    documented = {"pennation_angle_at_optimal": 0.0, "max_contraction_velocity": 10.0, "FmaxTendonStrain": 0.04,
                  "FmaxMuscleStrain": 0.6, "KshapeActive": 0.45, "KshapePassive": 5.0, "Af": 0.25, "Flen": 1.4,
                  "fv_linear_extrap_threshold": 0.95, "maximum_pennation_angle": acos(0.1),
                  "minimum_activation": 0.01}
    assert THELEN_DEFAULTS == documented
    for field, value in {**documented, **kept}.items():
        assert getattr(bare, field)[0] == value, field


@pytest.mark.parametrize("change, message", [
    (dict(kind="Millard2012EquilibriumMuscle"), "is a Millard2012EquilibriumMuscle"),
    (dict(properties={"optimal_fiber_length": 0.1, "tendon_slack_length": 0.2}), "has no max_isometric_force"),
    (dict(properties={"max_isometric_force": 1.0, "optimal_fiber_length": 0.1, "tendon_slack_length": 0.2,
                      "Flen": 0.9}), "Flen must exceed 1")])
def test_a_muscle_opensim_would_refuse_is_named(muscles, change, message):
    bad = replace(muscles[3], **change)
    with pytest.raises(ValueError, match=f"{bad.name!r}.*{message}"):
        thelen_parameters(muscles[:3] + (bad,))


# --- curves ------------------------------------------------------------------------------------------------------

def test_force_length_curves_and_pennation(ref, params):
    lopt = params.optimal_fiber_length
    lce = ref["curve_fiber_length"]
    # OpenSim clamps the fibre-length state at the minimum fibre length; max error 0 m
    np.testing.assert_allclose(lce, np.maximum(ref["curve_norm_fiber_length"][:, None] * lopt,
                                               params.minimum_fiber_length), rtol=0, atol=1e-15)
    # max errors 2.2e-16 rad, 1.1e-16, 1.7e-18
    np.testing.assert_allclose(pennation_angle(params, lce), ref["curve_pennation_angle"], rtol=0, atol=1e-15)
    np.testing.assert_allclose(active_force_length(params, lce / lopt), ref["curve_fal"], rtol=0, atol=1e-15)
    np.testing.assert_allclose(passive_force_length(params, lce / lopt), ref["curve_fpe"], rtol=1e-14, atol=1e-15)


def test_tendon_force_length(ref, params):
    force = params.max_isometric_force * tendon_force_length(params, ref["curve_tendon_strain"][:, None])
    valid = ~np.isnan(ref["curve_tendon_force"])
    assert valid.sum() > 1000
    # max error 9.3e-11 N = 3.7e-14 F_iso
    error = np.abs(force - ref["curve_tendon_force"]) / params.max_isometric_force
    assert error[valid].max() < 1e-13


def test_force_velocity_both_ways(ref, params):
    a = ref["activations"][:, None, None]
    fv, velocity = ref["curve_fv"], ref["curve_norm_fiber_velocity"]
    valid = ~np.isnan(fv)
    threshold = np.broadcast_to(params.fv_linear_extrap_threshold * params.Flen, fv.shape)
    assert (fv[valid] < 0).any() and (fv[valid] > threshold[valid]).any()    # both extrapolations are reached
    # Thelen's eq. 6 with OpenSim's extrapolation on both sides; max error 6.8e-13 (|v| up to 675)
    np.testing.assert_allclose(force_velocity_inverse(params, fv, a)[valid], velocity[valid], rtol=1e-14, atol=1e-12)
    # its inverse, zero where OpenSim's force balance asks for a negative multiplier; max error 2.7e-13
    back = force_velocity(params, velocity, a)
    np.testing.assert_allclose(back[valid], np.maximum(fv[valid], 0.0), rtol=0, atol=1e-12)
    # the inverse as OpenSim's calcActiveFiberForceAlongTendon(a, l_opt, v) applies it (Newton, 1e-6 on velocity):
    # max error 2.1e-8 N = 1.3e-11 relative
    v = ref["fvinv_norm_fiber_velocity"][None, :, None]
    force = (params.max_isometric_force * a * force_velocity(params, v, a)
             * np.cos(params.pennation_angle_at_optimal))
    np.testing.assert_allclose(force, ref["fvinv_force"], rtol=1e-10, atol=1e-9)


def test_force_velocity_round_trip(params):
    a = np.array([0.01, 0.2, 1.0])[:, None, None]
    v = np.linspace(-1.5, 1.5, 61)[None, :, None]
    fv = force_velocity(params, v, a)
    moving = v > -(0.25 + 0.75 * a)      # below the maximum shortening velocity the force is zero
    v = np.broadcast_to(v, fv.shape)
    np.testing.assert_allclose(np.where(moving, force_velocity_inverse(params, fv, a), v), v, rtol=0, atol=1e-13)
    assert np.all(fv[~np.broadcast_to(moving, fv.shape)] == 0.0)
    assert np.all(np.diff(fv, axis=1) >= 0.0)


# --- rigid tendon: static optimisation ---------------------------------------------------------------------------

def test_rigid_tendon_active_force_is_static_optimisations(ref, params):
    force = rigid_tendon_active_force(params, ref["mt_length"], ref["mt_speed"])
    expected = ref["so_active_force"]
    assert force.shape == expected.shape == (21, 3, 92)
    # zero where the path is shorter than tendon slack length + minimum fibre length along the tendon, or the
    # fibre shortens faster than its maximum velocity: the same entries as OpenSim
    np.testing.assert_array_equal(force == 0.0, expected == 0.0)
    # max error 7.6e-8 N = 7.6e-11 relative
    np.testing.assert_allclose(force, expected, rtol=1e-10, atol=1e-9)


def test_rigid_tendon_passive_force(ref, params):
    """At zero tendon strain OpenSim's force balance gives fv = -f_PE / (a f_AL), and the static-optimisation force
    at zero speed is F_iso f_AL cos(pennation): so F_iso f_PE cos(pennation) = -fv · a · so_active_force."""
    zero = list(ref["curve_tendon_strain"]).index(0.0)
    expected = -ref["curve_fv"][:, zero] * ref["activations"][:, None] * ref["so_active_force"][0, 0]
    passive = rigid_tendon_passive_force(params, ref["mt_length"][0, 0], ref["mt_speed"][0, 0])
    valid = ~np.isnan(expected)
    assert (expected[valid] > 100.0).any()
    # max error 1.1e-12 N
    np.testing.assert_allclose(np.broadcast_to(passive, expected.shape)[valid], expected[valid], rtol=0, atol=1e-10)


def test_static_optimisation_applies_no_passive_force(ref):
    """OpenSim's StaticOptimizationTarget overrides each muscle's actuation with activation · active force: at zero
    activation the accelerations equal those with the muscles switched off, passive fibre force and all."""
    np.testing.assert_array_equal(ref["udot_so_zero"], ref["udot_muscles_off"])
    assert np.abs(ref["udot_muscles_on"] - ref["udot_muscles_off"]).max() > 1.0


# --- elastic-tendon equilibrium ----------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def solved(ref, params):
    lmt = np.broadcast_to(ref["mt_length"][:, 0], ref["eq_status"].shape)   # zero speeds: speed set 0
    return lmt, equilibrium(params, lmt, ref["activations"][:, None, None])


def test_equilibrium_where_opensim_converged(ref, params, solved):
    lmt, eq = solved
    status, fiso = ref["eq_status"], params.max_isometric_force
    converged = status == 0          # status 2 (OpenSim could not equilibrate) is skipped; there is none here
    assert converged.sum() > 5000 and eq.converged.all()
    assert not eq.at_minimum[converged].any()
    # OpenSim stops at a balance of 1e-8 F_iso: its fibre lengths satisfy this module's balance to that, and the
    # differences below follow from it (max errors 4.8e-10 m, 1.1e-7 rad at a 5 mm fibre pennated 59 degrees,
    # 9.9e-9, 5.5e-8 and 4.8e-9 F_iso)
    lce = ref["eq_fiber_length"]
    cos_phi = np.cos(pennation_angle(params, lce))
    strain = (lmt - lce * cos_phi) / params.tendon_slack_length - 1.0
    norm = lce / params.optimal_fiber_length
    fiber = ref["activations"][:, None, None] * active_force_length(params, norm) + passive_force_length(params, norm)
    opensim_balance = fiber * cos_phi - tendon_force_length(params, strain)
    assert np.abs(opensim_balance[converged]).max() <= OPENSIM_EQUILIBRIUM_TOLERANCE
    assert np.abs(eq.fiber_length - ref["eq_fiber_length"])[converged].max() < 1e-9
    assert np.abs(eq.pennation_angle - ref["eq_pennation_angle"])[converged].max() < 2e-7
    for key, tolerance in (("tendon_force", 2e-8), ("active_fiber_force", 1e-7), ("passive_fiber_force", 1e-8)):
        error = np.abs(getattr(eq, key) - ref[f"eq_{key}"]) / fiso
        assert error[converged].max() < tolerance, key


def test_equilibrium_at_the_minimum_fibre_length(ref, params, solved):
    """Where OpenSim leaves the fibre at its minimum length (status 1), so does this module, with the same values
    (max error 0) -- except where OpenSim's Newton iteration stalls at a zero-length straight fibre whose forces do
    not balance (glut_med2_l at activations 0.05 and 0.3, its path 0.5 mm longer than its tendon): there this module
    finds the equilibrium, a fibre under a millimetre long."""
    lmt, eq = solved
    at_minimum = ref["eq_status"] == 1
    both = at_minimum & eq.at_minimum
    assert both.sum() >= 230 and not (eq.at_minimum & ~at_minimum).any()
    for key in ("fiber_length", "pennation_angle", "tendon_force", "active_fiber_force", "passive_fiber_force"):
        np.testing.assert_allclose(getattr(eq, key)[both], ref[f"eq_{key}"][both], rtol=0, atol=1e-12, err_msg=key)
    stalled = at_minimum & ~eq.at_minimum
    assert [str(name) for name in ref["muscle_names"][np.nonzero(stalled)[2]]] == ["glut_med2_l"] * 2
    fiso = params.max_isometric_force
    opensim_imbalance = (ref["eq_active_fiber_force"] + ref["eq_passive_fiber_force"] - ref["eq_tendon_force"]) / fiso
    balance = (eq.active_fiber_force + eq.passive_fiber_force) * np.cos(eq.pennation_angle) - eq.tendon_force
    assert np.all(ref["eq_fiber_length"][stalled] == 0.0)
    assert np.all(np.abs(opensim_imbalance[stalled]) < 1e-12)   # OpenSim's active force is its balance residue ...
    fiber_force_at_zero = fiso * ref["activations"][:, None, None] * active_force_length(params, 0.0)
    opensim_residue = np.abs(fiber_force_at_zero - ref["eq_tendon_force"]) / fiso
    assert np.all(opensim_residue[stalled] > 1e-3)   # ... not a f_AL F_iso, what a zero-length fibre develops
    assert np.all((eq.fiber_length[stalled] > 0) & (eq.fiber_length[stalled] < 1e-3))
    assert np.all(np.abs(balance[stalled]) < 1e-12 * np.broadcast_to(fiso, lmt.shape)[stalled])


def test_equilibrium_on_random_lengths(params):
    """Any path length and activation: a balanced fibre or one at its minimum length whose force exceeds the
    tendon's, never a failure."""
    rng = np.random.default_rng(3)
    lmt = params.tendon_slack_length + params.optimal_fiber_length * rng.uniform(-0.5, 2.5, (2000, 92))
    eq = equilibrium(params, lmt, rng.uniform(0.0, 1.0, (2000, 1)))
    assert eq.converged.all() and 0.05 < eq.at_minimum.mean() < 0.5
    force_along = (eq.active_fiber_force + eq.passive_fiber_force) * np.cos(eq.pennation_angle)
    fiso = params.max_isometric_force
    assert np.abs(force_along - eq.tendon_force)[~eq.at_minimum].max() < 1e-12 * fiso.max()
    assert np.all(eq.fiber_length >= params.minimum_fiber_length)
