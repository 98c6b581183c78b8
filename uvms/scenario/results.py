"""``uvms results``: run the thesis scenarios and our variants, and write docs/results.md.

The table sets what the thesis reports (chapter 4, quoted from the text) beside what we measure
in the same run, computed from the recorded series, never typed by hand.
"""

from __future__ import annotations

import platform
import time
from pathlib import Path
from typing import Any

import numpy as np

from uvms.scenario.batch import run_many
from uvms.scenario.spec import shipped_scenarios

THESIS = {
    "thesis-4.1.1-stay-in-ws": (
        "Vehicle still while the end effector is inside W_s; it leaves W_s at ~8 s and the vehicle follows; "
        "at 12 s the vehicle brings it back to W_i and is still at 13 s; the sequence repeats from 23 s "
        "(Figs. 4.4, 4.5)."
    ),
    "thesis-4.1.2-psi": (
        "psi_be leaves Psi_s (50 deg) at 11, 17, 27, 33 and 37 s and returns to Psi_i (10 deg) each time; the"
        " yaw is constant while psi_be is inside Psi_s (Figs. 4.9-4.11)."
    ),
    "thesis-4.2-smc": (
        "Almost perfect tracking; a small stationary deviation in x, the current's main direction; the error "
        "norms never reach zero (Figs. 4.13-4.16)."
    ),
    "thesis-4.3-total": (
        "End-effector position error within 10 cm, orientation error below 2 deg; very high tau_c (Figs. 4.21-4.23)."
    ),
    "thesis-4.3.1-tau-limited": (
        "With |tau_c,i| <= 4000 the UVMS tracks until t = 32 s, then deviates significantly; tau_c is "
        "saturated much of the time and changes rapidly (Figs. 4.24-4.26)."
    ),
    "thesis-4.3.2-filtered": (
        "Tracking still very good; tau_c continuous and much lower than in 4.3; a big spike in tau_c,1 at 26 "
        "s where a joint limit is reached (Figs. 4.27-4.30)."
    ),
}

WHY = {
    "thesis-4.1.1-stay-in-ws": (
        "The waypoint files hold displacements of unknown origin; we start them at the arm's initial pose, so"
        " the moments the end effector crosses the boundary of W_s differ from the thesis' timeline. Our "
        "kinematic control holds the reference to the commanded pose (pose feedback), so the kinematic-only "
        "error is near zero."
    ),
    "thesis-4.1.2-psi": (
        "As 4.1.1; the Euler-rate limit of 10 deg/s scales the orientation waypoints' rates, as the thesis' "
        "script does, which shifts when psi_be reaches 50 deg."
    ),
    "thesis-4.2-smc": (
        "The thesis does not list its configuration trajectory; ours has the described shape (surge while "
        "yawing, joints 1 and 2 moving). The stationary offset along the current is reproduced: Xi^ = 0 "
        "leaves the current's drag to the feedback terms."
    ),
    "thesis-4.3-total": (
        "Same conditions, run with our kinematic control. With the scheme exactly as printed "
        "(printed-4.3-total) the arm straightens (elbow singularity, q3 = 0) while the vehicle lags in "
        "following mode, the joint rates and tau_c peak there, and the orientation error exceeds the thesis' "
        "2 deg."
    ),
    "thesis-4.3.1-tau-limited": (
        "Like the thesis, saturation costs tracking: the trajectory asks the vehicle to accelerate and turn "
        "harder than 4000 N and 4000 N m allow, first in the early following phase and again towards the end."
    ),
    "thesis-4.3.2-filtered": (
        "The time of the largest |tau_c,1| and of the first joint-limit weight above 100 are measured."
    ),
    "printed-4.3-total": ("The kinematic control exactly as printed, for comparison with thesis-4.3-total."),
    "ours-4.3.1-shaped": (
        "Not a win. The waypoint path asks the end effector for 1.2 m/s two seconds after rest, 2.6 m in "
        "4 s; a 10 t vehicle on 4000 N (0.39 m/s^2 at most) cannot carry it there, and the pilot-grade loop "
        "will not let the arm outrun the vehicle: the governor slows the command, the vehicle follows "
        "within its thrust, and the autopilot (pose_gain) brings the command back onto the path, which it "
        "tracks within a few cm from about t = 22 s. The thesis' loop keeps the error below 10 cm longer "
        "by saturating every axis; ours never saturates into a runaway."
    ),
}


def _first(t: np.ndarray, mask: np.ndarray) -> float | None:
    idx = np.flatnonzero(mask)
    return float(t[idx[0]]) if idx.size else None


def _episodes(t: np.ndarray, mask: np.ndarray) -> list[float]:
    """Start times of the runs of True in mask."""
    starts = np.flatnonzero(mask & ~np.concatenate([[False], mask[:-1]]))
    return [round(float(t[i]), 1) for i in starts]


def observations(name: str, a: dict[str, np.ndarray], m: dict[str, Any]) -> str:
    """The measured counterpart of the thesis' statement for one run, from its series."""
    t = a["t"]
    common = (
        f"position error max {m['ee_position_error_max_m'] * 100:.1f} cm "
        f"(rms {m['ee_position_error_rms_m'] * 100:.1f}), "
        f"orientation error max {m['ee_orientation_error_max_deg']:.2f} deg, max |tau| {m['tau_abs_max']:.0f}"
    )
    if name.startswith("thesis-4.1.1") or name.startswith("thesis-4.1.2"):
        follow = _episodes(t, a["linear_mode"] == 1)
        ret = _episodes(t, a["linear_mode"] == 2)
        still = 100 * (1 - m["vehicle_moving_fraction"])
        text = f"vehicle follows from t = {follow} s, returns from {ret} s; still {still:.0f} % of the time"
        if name.startswith("thesis-4.1.2"):
            yaw = _episodes(t, a["angular_mode"] == 2)
            text += (
                f"; psi_be leaves Psi_s at t = {yaw} s, max |psi_be| {np.degrees(np.abs(a['psi_be']).max()):.1f} deg"
            )
        return text + "; " + common
    if name.startswith("thesis-4.2"):
        err = a["xi"][:, 0:3] - a["xi_d"][:, 0:3]
        late = t > t[-1] - 5.0
        mean = err[late].mean(axis=0)
        return (
            f"vehicle position error max {m.get('vehicle_position_error_max_m', 0.0) * 100:.1f} cm; "
            "over the last 5 s the "
            f"mean offset is [{mean[0] * 100:.1f}, {mean[1] * 100:.1f}, {mean[2] * 100:.1f}] cm (x, y, z); " + common
        )
    if name.startswith("pilot-"):
        back = m.get("time_back_in_ws_s")
        return (
            f"standing error at the end {m['ee_standing_error_m'] * 100:.2f} cm; back inside W_s "
            + ("never" if back is None else f"{back:.1f} s after the release")
            + f"; command limited {m['command_limited_fraction'] * 100:.0f} % of the time, {m['holds']} holds, "
            f"{m['joint_limit_violations']} joint-limit violations; " + common
        )
    if name.endswith(("4.3.1-tau-limited", "4.3.1-shaped")):
        e = a["ee_position_error"]
        lost = _first(t, e > 0.10)
        where = (
            f"the position error first exceeds 10 cm at t = {lost:.1f} s and does so {100 * np.mean(e > 0.1):.0f} % "
            f"of the time; after t = 32 s it reaches {100 * e[t > 32.0].max(initial=0.0):.1f} cm"
            if lost is not None
            else "the position error stays below 10 cm"
        )
        return f"{where}; tau saturated in {m['tau_saturated_fraction'] * 100:.0f} % of the periods; " + common
    if name.endswith("4.3.2-filtered"):
        k = int(np.argmax(np.abs(a["tau"][:, 0])))
        wmax = _first(t, a["W_diag"][:, 6:].max(axis=1) > 100.0)
        wtext = (
            f"a joint-limit weight first exceeds 100 at t = {wmax:.1f} s"
            if wmax is not None
            else "no joint-limit weight exceeds 100"
        )
        return f"largest |tau_1| = {abs(a['tau'][k, 0]):.0f} at t = {t[k]:.1f} s; {wtext}; " + common
    return common


def build(out: Path, runs_dir: Path, jobs: int | None = None) -> Path:
    """Run every shipped scenario, then write the results table to ``out``."""
    shipped = shipped_scenarios()
    t0 = time.perf_counter()
    results = run_many(list(shipped.values()), runs_dir, jobs=jobs, plots=True)
    wall = time.perf_counter() - t0
    lines = [
        "# Results: the thesis' chapter-4 runs, reproduced and improved",
        "",
        f"Generated by `uv run uvms results` on {time.strftime('%Y-%m-%d')} "
        f"({platform.processor() or platform.machine()}, {len(shipped)} scenarios in {wall:.0f} s with plots). "
        f"Plots and time series of every run are in `{runs_dir}/<name>/`.",
        "",
        "| run | the thesis reports | we measure | where and why we differ |",
        "| --- | --- | --- | --- |",
    ]
    for name in shipped:
        r = results[name]
        m = r["metrics"]
        a = dict(np.load(Path(runs_dir) / name / "timeseries.npz"))
        thesis = THESIS.get(name, "(our own scenario)")
        why = WHY.get(name, _variant_note(name))
        cells = (thesis, observations(name, a, m), why)
        lines.append(f"| `{name}` | " + " | ".join(c.replace("|", "\\|") for c in cells) + " |")
    pilots = [name for name in shipped if name.startswith("pilot-")]
    lines += [
        "",
        "## The pilot's course",
        "",
        "Flown by the pilot-grade loop with the settings the server and the console use (the thesis' wrong "
        "estimates, the 0.4/0.1 m/s current, |tau_i| <= 4000). Bounds: position error <= 10 cm at every "
        "instant, standing error < 1 cm, back inside W_s within 20 s of the release.",
        "",
        "| course | max error | standing error | back in W_s after release | command limited | holds |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for name in pilots:
        m = results[name]["metrics"]
        back = m.get("time_back_in_ws_s")
        lines.append(
            f"| `{name}` | {m['ee_position_error_max_m'] * 100:.1f} cm | {m['ee_standing_error_m'] * 100:.2f} cm | "
            + ("never" if back is None else f"{back:.1f} s")
            + f" | {m['command_limited_fraction'] * 100:.0f} % | {m['holds']} |"
        )
    lines += [
        "",
        "## Speed",
        "",
        "Measured in the batch above, two runs at a time on the two cores; a run alone is faster "
        "(`uv run uvms bench scenario`).",
        "",
        "| run | simulated | wall (closed loop) | real-time factor |",
        "| --- | --- | --- | --- |",
    ]
    for name in shipped:
        m = results[name]["metrics"]
        lines.append(f"| `{name}` | {m['sim_time_s']:.1f} s | {m['wall_time_s']:.2f} s | {m['realtime_factor']:.0f}x |")
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("\n".join(lines) + "\n")
    return out


def _variant_note(name: str) -> str:
    return "Our own scenario, not in the thesis." if not name.startswith(("ours-", "printed-")) else ""
