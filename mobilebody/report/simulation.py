"""Figure of a forward simulation: simulated circle contact forces against the measured vertical GRF per foot, and
the pelvis residual forces the tracking needed."""

from __future__ import annotations

import json
from collections.abc import Iterable
from dataclasses import asdict
from pathlib import Path

import numpy as np

from ..constants import STANDARD_GRAVITY
from ..io import write_csv
from ..io._atomic import OutputSet
from ..model.lowerbody import COORDINATES

__all__ = ["simulation_figure", "SIMULATION_OUTPUTS", "simulation_outputs", "write_simulation", "simulation_lines"]

#: what ``mobilebody simulate`` writes into its output folder
SIMULATION_OUTPUTS = ("foot_parameters.json", "simulation.json", "simulation.csv", "simulation.png")


def simulation_outputs(out_dir: str | Path) -> list[Path]:
    return [Path(out_dir) / name for name in SIMULATION_OUTPUTS]


def _table(result) -> dict[str, np.ndarray]:
    table = {"time": result.time}
    for k, name in enumerate(list(COORDINATES) + ["L_forefoot_ry", "R_forefoot_ry"]):
        table[name] = result.q[:, k]
    for s in "LR":
        table[f"{s}_hind_contact_N"] = result.contact_normal[s][:, 0]
        table[f"{s}_fore_contact_N"] = result.contact_normal[s][:, 1]
        table[f"{s}_grf_vertical_measured_N"] = result.grf_measured[s][:, 2]
        for k, axis in enumerate("xy"):
            if result.contact_shear:
                table[f"{s}_shear_{axis}_N"] = result.contact_shear[s][:, k]
            table[f"{s}_grf_{axis}_measured_N"] = result.grf_measured[s][:, k]
            if result.contact_cop:
                table[f"{s}_cop_{axis}_m"] = result.contact_cop[s][:, k]
                table[f"{s}_cop_{axis}_measured_m"] = result.cop_measured[s][:, k]
    for k, name in enumerate(COORDINATES[:6]):
        table[f"residual_{name}"] = result.residual_force[:, k]
    return table


def write_simulation(out_dir: str | Path, result, feet: dict, notes: dict, frames: tuple[int, int], body_mass: float,
                     motion: str | Path, inputs: Iterable[str | Path | None] = ()) -> list[Path]:
    """The feet (JSON), the run's metrics (JSON), its time series (CSV) and its figure (PNG), as one set;
    ``frames``: the Vicon numbers of the first and last simulated frame."""
    paths = simulation_outputs(out_dir)
    with OutputSet(paths, [motion, *inputs]) as out:
        out.stage(paths[0]).write_text(json.dumps(
            {"source": str(motion), "units": "SI (m, N·m/rad, N/m^e)",
             **{s: {"parameters": asdict(feet[s]), **notes[s]} for s in "LR"}}, indent=1, default=float) + "\n")
        out.stage(paths[1]).write_text(json.dumps(
            {"source": str(motion), "first_frame": int(frames[0]), "last_frame": int(frames[1]), **result.metrics},
            indent=1) + "\n")
        write_csv(out.stage(paths[2]), _table(result), precision=8)
        simulation_figure(result, body_mass, f"{Path(motion).name}: forward simulation").savefig(
            out.stage(paths[3]), format="png", dpi=100)
    return paths


def simulation_lines(result, notes: dict) -> list[str]:
    """What ``mobilebody simulate`` prints: each foot's vertical GRF against the plates, tracking and residuals."""
    m = result.metrics
    lines = [f"{s} foot: {'identified' if notes[s]['identified'] else 'default element (' + notes[s]['reason'] + ')'}"
             f"; vertical GRF RMS {m[s]['vertical_grf_rms_N']:.0f} N ({m[s]['vertical_grf_rms_bw']:.2f} BW) over "
             f"{100 * m[s]['compared_fraction']:.0f} % of the samples" for s in "LR"]
    lines.append(f"tracking RMS: pelvis {m['pelvis_tracking_rms_m'] * 1000:.1f} mm, joints "
                 f"{m['joint_tracking_rms_deg']:.2f} deg; pelvis residual force RMS {m['residual_force_rms_bw']:.2f} "
                 f"BW ({m['residual_force_rms_bw_where_measured']:.2f} where every ground reaction is measured; the "
                 f"inverse dynamics itself needs {m['inverse_dynamics_residual_force_rms_bw_where_measured']:.2f} BW "
                 f"there); real-time factor {m['real_time_factor']:.2f}")
    floors = m.get("floor_height_mm") or {}
    if any(v != 0.0 for v in np.ravel([floors[s] for s in floors])):
        # not a level walkway: say which floors the feet stood on (a staircase with plates in its steps)
        lines.append("floors (the plates' surfaces, mm): " + "; ".join(
            f"{s} " + " -> ".join(f"{v:.0f}" for v in np.atleast_1d(floors[s])) for s in "LR" if s in floors))
    reduction = m.get("residual_reduction")
    if reduction:
        before, after = reduction["before"], reduction["after"]
        lines.append(f"residual reduction (pelvis moved <= {max(reduction['pelvis_translation_max_mm']):.1f} mm, "
                     f"{max(reduction['pelvis_rotation_max_deg']):.1f} deg): inverse-dynamics residual force "
                     f"{before['force_rms_N']:.0f} -> {after['force_rms_N']:.0f} N RMS (Hicks: "
                     f"{after['hicks_force_bound_N']:.0f}), moment {before['moment_rms_Nm']:.1f} -> "
                     f"{after['moment_rms_Nm']:.1f} N·m (Hicks: {after['hicks_moment_bound_Nm']:.1f})")
    return lines


def _progression(result) -> np.ndarray:
    """Unit vector (2,) along the walk in the floor's plane: the pelvis's travel over the run."""
    travel = result.q[-1, :2] - result.q[0, :2]
    length = float(np.linalg.norm(travel))
    return travel / length if length > 0 else np.array([1.0, 0.0])


def simulation_figure(result, body_mass: float, title: str):
    """Per foot, simulated against measured vertical GRF; both feet's shear and centre of pressure along the walk;
    the pelvis's residual actuators."""
    from matplotlib.figure import Figure

    weight = body_mass * STANDARD_GRAVITY
    fig = Figure(figsize=(8.27, 11.69))
    rows = 5
    for k, side in enumerate("LR"):
        ax = fig.add_subplot(rows, 1, k + 1)
        normal = result.contact_normal[side] / weight
        ax.plot(result.time, result.grf_measured[side][:, 2] / weight, color="k", lw=2.5, alpha=0.4,
                label="measured (force plates)")
        ax.plot(result.time, normal.sum(axis=1), color="tab:blue", lw=1.2, label="simulated (both circles)")
        ax.plot(result.time, normal[:, 0], color="tab:orange", lw=0.7, ls="--", label="hind-foot circle")
        ax.plot(result.time, normal[:, 1], color="tab:green", lw=0.7, ls="--", label="fore-foot circle")
        m = result.metrics.get(side, {})
        ax.set_ylabel(f"{side} vertical GRF (BW)", fontsize=8)
        ax.set_title(f"{side}: RMS {m.get('vertical_grf_rms_bw', np.nan):.2f} BW where measured", fontsize=9)
        if k == 0:
            ax.legend(fontsize=7)
            fig.suptitle(f"{title} (real-time factor {result.real_time_factor:.2f})", fontsize=10)
    along = _progression(result)
    colours = {"L": "tab:red", "R": "tab:blue"}
    ax = fig.add_subplot(rows, 1, 3)
    for side in "LR":
        ax.plot(result.time, result.grf_measured[side][:, :2] @ along / weight, color=colours[side], lw=2.5,
                alpha=0.35, label=f"{side} measured")
        if result.contact_shear:
            ax.plot(result.time, result.contact_shear[side] @ along / weight, color=colours[side], lw=1,
                    label=f"{side} simulated (friction)")
    ax.set_ylabel("shear along the walk (BW)", fontsize=8)
    ax.set_title("anterior-posterior ground reaction", fontsize=9)
    ax.legend(fontsize=7, ncol=2)
    ax = fig.add_subplot(rows, 1, 4)
    for side in "LR":
        ax.plot(result.time, result.cop_measured[side] @ along if result.cop_measured else np.nan * result.time,
                color=colours[side], lw=2.5, alpha=0.35, label=f"{side} measured")
        if result.contact_cop:
            ax.plot(result.time, result.contact_cop[side] @ along, color=colours[side], lw=1,
                    label=f"{side} simulated")
    ax.set_ylabel("COP along the walk (m)", fontsize=8)
    ax.set_title("centre of pressure path", fontsize=9)
    ax.legend(fontsize=7, ncol=2)
    ax = fig.add_subplot(rows, 1, 5)
    for k, axis in enumerate("xyz"):
        ax.plot(result.time, result.residual_force[:, k] / weight, lw=1, label=f"pelvis {axis}")
    m = result.metrics
    ax.set_ylabel("pelvis residual force (BW)", fontsize=8)
    ax.set_title(f"residual force RMS {m.get('residual_force_rms_bw', np.nan):.2f} BW (of its parts, the inverse "
                 f"dynamics' own fed forward {m.get('inverse_dynamics_residual_force_rms_bw', np.nan):.2f}, the "
                 f"tracking {m.get('tracking_residual_force_rms_bw', np.nan):.2f}: they partly cancel)", fontsize=8)
    ax.set_xlabel("time (s)")
    ax.legend(fontsize=7)
    fig.tight_layout(rect=(0, 0, 1, 0.97))
    return fig
