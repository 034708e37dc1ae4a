"""Robustness campaigns: many randomised cases per controller profile, on local processes or
on a Dask cluster, with per-case figures of merit, a summary, CSV, and PNG figures.

A case is fully determined by (seed, index) and the campaign options: the random generator
of case `index` is `numpy.random.default_rng([seed, index])`, so any case of a 10⁵-case
campaign can be rerun alone (`auv campaign --seed S --only INDEX`) and the result does not
depend on the number of workers or their order.

What a case draws (defaults in CampaignOptions):
- model error: every entry of m, J0, M_a, J_a (upper triangle, mirrored: the matrices stay
  symmetric) and of the four damping vectors scaled by an independent factor in
  [1 − e, 1 + e]; a draw whose J0, M_a, J_a or generalised mass is not positive definite is
  drawn again from the same generator. The buoyancy keeps its ratio to the weight.
- ocean current: a direction uniform on the sphere, a magnitude uniform in [0, v_max];
  optionally slowly varying (a sinusoid of period 100–300 s about a base, |v| ≤ v_max).
- initial offsets: position uniform in a ball of radius r, heading uniform in ±ψ_max, then
  roll and pitch each uniform in ±attitude_offset_deg (drawn after the others, so a seed
  draws the same vehicles, currents, positions and headings with or without them).
The reference is the scenario's, or that of a trajectory mission file (`mission`). The loop
rates are the autopilot configuration's [rates], the physics rate the simulator's default.
"""

from __future__ import annotations

import concurrent.futures as cf
import csv
import dataclasses
import functools
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable

import numpy as np

from autopilot.config import DEFAULT_AUTOPILOT, Rates, load_autopilot_config
from autopilot.config.profiles import PROFILE_DIR, make_controller
from autopilot.geometry import euler_to_quat, quat_to_euler
from auv_tools.offline.closed_loop import RunRecord
from auv_tools.offline.compiled_loop import fly
from auv_tools.offline.metrics import compute_metrics
from simulator.model import DEFAULT_PHYSICS_HZ
from simulator.scenario import DEFAULT_SCENARIO, Current, Scenario, load_scenario
from simulator.vehicle import DEFAULT_VEHICLE, VehicleParams, load_vehicle

LOSS_ROLL_DEG = 30.0
"""|roll| beyond this is a loss of control."""
LOSS_REGROWTH_M = 0.5
"""|ξ̃| growing by more than this above its running minimum, after first coming within
0.5 m of the reference, is a loss of control (heading lost after reaching the track)."""
TAIL_FIRST = "tracks the reference tail first"
"""A mean surge speed below zero over the last 50 s is a loss of control too: the law can
track the circle backwards, which a torpedo-shaped vehicle cannot sustain (Munk moment)."""
CONVERGED_M = 0.1
"""A case converged if |ξ̃| stays below this over the last 50 s and control was never lost."""


@dataclass(frozen=True)
class CampaignOptions:
    """How cases are drawn and run (plain values only: it travels to the workers)."""

    model_error: float = 0.3            # relative, each entry in [1 − e, 1 + e]
    current_max: float = 0.3            # m/s
    varying_current: bool = False
    position_offset: float = 5.0        # m, radius of the ball around the scenario's ξ(0)
    heading_offset_deg: float = 10.0    # deg, ± around the initial yaw (beyond ~+15° the law may fly tail first)
    attitude_offset_deg: float = 0.0    # deg, initial roll and pitch each uniform in ± this
    duration: float | None = None       # s, None: the scenario's
    physics_hz: float = DEFAULT_PHYSICS_HZ  # RK4 steps per simulated second, as auv-sim
    scenario: str = str(DEFAULT_SCENARIO)
    vehicle: str = str(DEFAULT_VEHICLE)
    config: str = str(DEFAULT_AUTOPILOT)
    profile_dir: str = str(PROFILE_DIR)
    mission: str | None = None          # trajectory mission file: its reference instead of the scenario's
    per_tick: bool = False              # the per-tick loop even where the compiled one can fly (compiled_loop.py)


@dataclass(frozen=True)
class SlowCurrent(Current):
    """v_f(t) = v_f0 + a sin(2π t / period + phase): a current that drifts over minutes."""

    amplitude: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(3))
    period: float = 200.0
    phase: float = 0.0

    def velocity_at(self, t: float) -> np.ndarray:
        return self.velocity + self.amplitude * math.sin(2.0 * math.pi * t / self.period + self.phase)


@dataclass(frozen=True)
class Case:
    seed: int
    index: int
    vehicle: VehicleParams
    scenario: Scenario
    describe: dict              # the draws, for the CSV (current, offsets)


def _positive_definite(A: np.ndarray) -> bool:
    return bool(np.all(np.linalg.eigvalsh(0.5 * (A + A.T)) > 0))


def _scale_symmetric(A: np.ndarray, rng: np.random.Generator, e: float) -> np.ndarray:
    """Each entry of the upper triangle scaled independently, mirrored to keep A = Aᵀ."""
    factors = rng.uniform(1.0 - e, 1.0 + e, size=(3, 3))
    upper = np.triu(factors)
    return A * (upper + np.triu(upper, 1).T)


def perturb_vehicle(vehicle: VehicleParams, rng: np.random.Generator, e: float) -> VehicleParams:
    """The vehicle with every mass, inertia, added-mass and damping entry scaled (module doc);
    another vehicle's truth perturbs itself (Remus100Params.perturbed)."""
    if not isinstance(vehicle, VehicleParams):
        return vehicle.perturbed(rng, e)
    for _ in range(100):
        m = vehicle.m * rng.uniform(1.0 - e, 1.0 + e)
        J0 = _scale_symmetric(vehicle.J0, rng, e)
        M_a = _scale_symmetric(vehicle.M_a, rng, e)
        J_a = _scale_symmetric(vehicle.J_a, rng, e)
        damping = {k: getattr(vehicle, k) * rng.uniform(1.0 - e, 1.0 + e, size=3)
                   for k in ("K_dl", "K_dq", "K_Omega_l", "K_Omega_q")}
        candidate = vehicle.with_(m=m, F_b=vehicle.F_b * m / vehicle.m, J0=J0, M_a=M_a, J_a=J_a, **damping)
        if all(_positive_definite(A) for A in (J0, M_a, J_a, candidate.generalized_mass)):
            return candidate
    raise ValueError(f"could not draw a positive-definite vehicle with model error ±{e:.0%} in 100 tries")


def _unit_vector(rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


def make_case(seed: int, index: int, vehicle: VehicleParams, scenario: Scenario,
              options: CampaignOptions) -> Case:
    """Case `index` of campaign `seed`: a perturbed vehicle and a perturbed scenario."""
    rng = np.random.default_rng([seed, index])
    truth = perturb_vehicle(vehicle, rng, options.model_error) if options.model_error > 0 else vehicle
    speed = rng.uniform(0.0, options.current_max)
    v_f = speed * _unit_vector(rng)
    if options.varying_current:
        share = rng.uniform(0.2, 0.5)   # |base| + |amplitude| = speed ≤ current_max
        current = SlowCurrent(v_f * (1.0 - share), amplitude=speed * share * _unit_vector(rng),
                              period=rng.uniform(100.0, 300.0), phase=rng.uniform(0.0, 2.0 * math.pi))
    else:
        current = Current(v_f)
    offset = options.position_offset * rng.uniform() ** (1.0 / 3.0) * _unit_vector(rng)
    d_yaw = math.radians(rng.uniform(-options.heading_offset_deg, options.heading_offset_deg))
    d_roll, d_pitch = np.radians(rng.uniform(-options.attitude_offset_deg, options.attitude_offset_deg, size=2))
    roll, pitch, yaw = quat_to_euler(scenario.q0)
    scen = dataclasses.replace(scenario, xi0=scenario.xi0 + offset,
                               q0=euler_to_quat(roll + d_roll, pitch + d_pitch, yaw + d_yaw),
                               current=current, name=f"{scenario.name}#{seed}:{index}")
    describe = {"current_x": v_f[0], "current_y": v_f[1], "current_z": v_f[2], "current_speed": speed,
                "offset_x": offset[0], "offset_y": offset[1], "offset_z": offset[2],
                "heading_offset_deg": math.degrees(d_yaw), "roll_offset_deg": math.degrees(d_roll),
                "pitch_offset_deg": math.degrees(d_pitch)}
    return Case(seed, index, truth, scen, describe)


def case_metrics(run: RunRecord) -> dict:
    """The per-case figures of a campaign (see the LOSS_* and CONVERGED_M definitions)."""
    m = compute_metrics(run)
    err = run.err
    roll = np.abs(np.degrees(run.euler[:, 0])) if len(run.t) else np.zeros(1)
    reasons = []
    if run.diverged:
        reasons.append("diverged")
    if roll.max() > LOSS_ROLL_DEG:
        reasons.append(f"roll {roll.max():.0f}°")
    reached = np.nonzero(err < 0.5)[0]
    regrowth = 0.0
    if len(reached):
        after = err[reached[0]:]
        regrowth = float((after - np.minimum.accumulate(after)).max())
        if regrowth > LOSS_REGROWTH_M:
            reasons.append(f"|ξ̃| grew {regrowth:.1f} m after reaching the track")
    last50 = run.t >= run.t[-1] - 50.0 if len(run.t) else run.t
    if len(run.t) and float(np.mean(run.V[last50, 0])) < 0.0:
        reasons.append(TAIL_FIRST)
    loss = bool(reasons)
    max_last = m["max_err_last_50s"]
    return {
        "converged": bool(not loss and max_last is not None and max_last < CONVERGED_M),
        "loss_of_control": loss,
        "loss_reason": "; ".join(reasons),
        "settle_time_0p5": m["settle_time_0p5"],
        "settle_time_0p1": m["settle_time_0p1"],
        "max_err_last_50s": max_last,
        "rms_err_last_50s": m["rms_err_last_50s"],
        "final_err": float(err[-1]) if len(err) else None,
        "max_roll_deg": float(roll.max()),
        "regrowth_m": regrowth,
        "iae": m["iae"],
        "effort": m["effort"],
        "thrust_saturated_s": m["thrust_saturated_s"],
        "yaw_torque_saturated_s": m["torque_saturated_s"][2],
    }


@functools.lru_cache(maxsize=4)
def _base(vehicle_file: str, scenario_file: str) -> tuple[VehicleParams, Scenario]:
    return load_vehicle(vehicle_file), load_scenario(scenario_file)


@functools.lru_cache(maxsize=4)
def _mission_reference(file: str):
    from autopilot.mission.trajectory_file import load_trajectory_mission
    return load_trajectory_mission(file).reference


@functools.lru_cache(maxsize=4)
def _rates(config_file: str) -> Rates:
    return load_autopilot_config(config_file).rates


@functools.lru_cache(maxsize=8)
def _controller(profile: str, config_file: str, profile_dir: str):
    return make_controller(profile, config_file, profile_dir)


def case_flight(profile: str, seed: int, index: int, options: CampaignOptions) -> tuple[Case, RunRecord, str | None]:
    """Build and run one case: (case, run, None) from the compiled loop, or with the reason it
    ran on the per-tick path (compiled_loop.fly); both give the same record."""
    vehicle, scenario = _base(options.vehicle, options.scenario)
    case = make_case(seed, index, vehicle, scenario, options)
    controller = _controller(profile, options.config, options.profile_dir)
    reference = _mission_reference(options.mission) if options.mission else None
    run, fallback = fly(controller, case.vehicle, case.scenario, duration=options.duration,
                        rates=_rates(options.config), physics_hz=options.physics_hz,
                        reference=reference, name=profile, per_tick=options.per_tick)
    return case, run, fallback


def case_run(profile: str, seed: int, index: int, options: CampaignOptions) -> tuple[Case, RunRecord]:
    """Build and run one case (used by the workers, and again for the worst-case figures)."""
    case, run, _ = case_flight(profile, seed, index, options)
    return case, run


def loop_notes(profiles: Iterable[str], seed: int, index: int, options: CampaignOptions) -> dict[str, str | None]:
    """Per profile, why its cases run on the per-tick path (None: compiled), from a one-frame
    flight of case `index`; that flight also compiles the loop into numba's on-disk cache once,
    here, so that a pool's workers load it instead of each compiling it."""
    one_frame = dataclasses.replace(options, duration=1.0 / _rates(options.config).inner_hz)
    return {p: case_flight(p, seed, index, one_frame)[2] for p in profiles}


def run_case(task: tuple[str, int, int, CampaignOptions]) -> dict:
    """One case → one CSV row. Module-level and fed plain values, so it pickles to any worker."""
    profile, seed, index, options = task
    case, run = case_run(profile, seed, index, options)
    return {"profile": profile, "seed": seed, "index": index, **case.describe, **case_metrics(run)}


def tasks(profiles: Iterable[str], seed: int, indices: Iterable[int], options: CampaignOptions) -> list:
    indices = list(indices)
    return [(p, seed, i, options) for p in profiles for i in indices]


def run_campaign(task_list: list, workers: int | None = None, dask_address: str | None = None,
                 on_result: Callable[[dict], None] | None = None) -> list[dict]:
    """Run every task; results in task order. `workers=1` runs in this process; otherwise a
    process pool of `workers`, or the Dask cluster at `dask_address` through its
    concurrent.futures executor (the same code path)."""
    results: list[dict | None] = [None] * len(task_list)

    def collect(futures: dict) -> None:
        for fut in cf.as_completed(futures):
            row = fut.result()
            results[futures[fut]] = row
            if on_result:
                on_result(row)

    if dask_address:
        try:
            from distributed import Client
        except ImportError as exc:
            raise RuntimeError("--dask needs dask.distributed: pip install 'dask[distributed]'") from exc
        with Client(dask_address) as client:
            executor = client.get_executor()
            collect({executor.submit(run_case, t): k for k, t in enumerate(task_list)})
    elif workers == 1:
        for k, t in enumerate(task_list):
            results[k] = run_case(t)
            if on_result:
                on_result(results[k])
    else:
        with cf.ProcessPoolExecutor(max_workers=workers) as pool:
            collect({pool.submit(run_case, t): k for k, t in enumerate(task_list)})
    return results


SUMMARY_FIGURES = ("settle_time_0p5", "settle_time_0p1", "max_err_last_50s", "max_roll_deg", "iae")


def _stats(values: list) -> dict:
    """Median / 90 % / worst; a case that never settled counts as infinitely bad (None → worst)."""
    finite = [v for v in values if v is not None]
    never = len(values) - len(finite)
    if not values:
        return {"median": None, "p90": None, "worst": None, "never": 0}
    padded = np.array(finite + [math.inf] * never, dtype=float)
    q = np.quantile(padded, [0.5, 0.9], method="higher")
    fin = lambda x: float(x) if math.isfinite(x) else None  # noqa: E731
    return {"median": fin(q[0]), "p90": fin(q[1]), "worst": fin(padded.max()), "never": never}


def summarize(results: list[dict]) -> dict:
    """Per profile: counts, median / 90 % / worst of each figure, and the failing cases."""
    out = {}
    for profile in dict.fromkeys(r["profile"] for r in results):
        rows = [r for r in results if r["profile"] == profile]
        failing = [{"seed": r["seed"], "index": r["index"],
                    "reason": r["loss_reason"] or f"max |ξ̃| over the last 50 s {r['max_err_last_50s']:.3f} m"}
                   for r in rows if not r["converged"]]
        out[profile] = {
            "cases": len(rows),
            "converged": sum(r["converged"] for r in rows),
            "loss_of_control": sum(r["loss_of_control"] for r in rows),
            "figures": {k: _stats([r[k] for r in rows]) for k in SUMMARY_FIGURES},
            "failing": failing,
        }
    return out


HEADING_BINS_DEG = (0.0, 30.0, 60.0, 90.0, 120.0, 150.0, 180.0)
"""Bins of |initial heading offset| for the time to join (join_time_by_heading)."""


def join_time_by_heading(results: list[dict], bins=HEADING_BINS_DEG) -> list[dict]:
    """Per profile and bin of |heading offset|: cases, converged, and the median / worst time
    to stay within 0.1 m of the reference (the time to join; None: a case never did)."""
    rows = []
    for profile in dict.fromkeys(r["profile"] for r in results):
        mine = [r for r in results if r["profile"] == profile]
        for lo, hi in zip(bins[:-1], bins[1:]):
            inside = [r for r in mine if lo <= abs(r["heading_offset_deg"]) < hi or
                      (hi == bins[-1] and abs(r["heading_offset_deg"]) == hi)]
            if not inside:
                continue
            st = _stats([r["settle_time_0p1"] for r in inside])
            rows.append({"profile": profile, "heading_lo_deg": lo, "heading_hi_deg": hi, "cases": len(inside),
                         "converged": sum(r["converged"] for r in inside), "median_s": st["median"],
                         "worst_s": st["worst"], "never": st["never"]})
    return rows


def write_csv(results: list[dict], file: Path) -> Path:
    file.parent.mkdir(parents=True, exist_ok=True)
    with open(file, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(results[0]))
        writer.writeheader()
        writer.writerows(results)
    return file


def worst_cases(results: list[dict], profile: str, n: int = 3) -> list[dict]:
    """The n worst cases of a profile: lost control first, then by max |ξ̃| over the last 50 s."""
    rows = [r for r in results if r["profile"] == profile]
    key = lambda r: (r["loss_of_control"], not r["converged"], r["max_err_last_50s"] or math.inf)  # noqa: E731
    return sorted(rows, key=key, reverse=True)[:n]


def _join_vs_heading(plt, results: list[dict], profiles: list[str], out: Path, options: CampaignOptions) -> list[Path]:
    """The time to join (stay within 0.1 m) against the initial heading offset, each case a
    dot, a case that never joined or lost control a cross at the top; and its table by bins."""
    table = join_time_by_heading(results)
    files = [write_csv(table, out / "join_vs_heading.csv")] if table else []
    duration = max((r["settle_time_0p1"] or 0.0) for r in results) or 1.0
    top = duration * 1.08
    fig, axes = plt.subplots(1, len(profiles), figsize=(3.6 * len(profiles), 3.0), sharey=True, squeeze=False)
    for ax, p in zip(axes[0], profiles):
        mine = [r for r in results if r["profile"] == p]
        ok = [r for r in mine if r["converged"] and r["settle_time_0p1"] is not None]
        bad = [r for r in mine if r not in ok]
        ax.plot([r["heading_offset_deg"] for r in ok], [r["settle_time_0p1"] for r in ok], ".", ms=2.5)
        if bad:
            ax.plot([r["heading_offset_deg"] for r in bad], [top] * len(bad), "rx", ms=5,
                    label=f"{len(bad)} not converged")
            ax.legend(loc="lower right", fontsize=7)
        ax.set_title(f"{p} ({len(ok)}/{len(mine)})", fontsize=9)
        ax.set_xlabel("initial heading offset [deg]")
        lim = max(options.heading_offset_deg, 1.0)
        ax.set_xlim(-lim * 1.02, lim * 1.02)
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("time to stay within 0.1 m [s]")
    fig.tight_layout()
    files.append(out / "join_vs_heading.png")
    fig.savefig(files[-1], dpi=80)
    plt.close(fig)
    return files


def write_figures(results: list[dict], out: Path, options: CampaignOptions, n_worst: int = 3) -> list[Path]:
    """Histograms of the summary figures (all profiles overlaid) and, per profile, the tracks
    and |ξ̃|(t) of its worst cases (rerun here from their (seed, index))."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    files = []
    profiles = list(dict.fromkeys(r["profile"] for r in results))
    labels = {"settle_time_0p5": "time to stay within 0.5 m [s]", "settle_time_0p1": "time to stay within 0.1 m [s]",
              "max_err_last_50s": "max |ξ̃| over the last 50 s [m]", "max_roll_deg": "max |roll| [deg]",
              "iae": "∫|ξ̃| dt [m·s]"}
    fig, axes = plt.subplots(1, len(SUMMARY_FIGURES), figsize=(4 * len(SUMMARY_FIGURES), 3.4))
    for ax, key in zip(axes, SUMMARY_FIGURES):
        values = {p: [r[key] for r in results if r["profile"] == p and r[key] is not None] for p in profiles}
        allv = [v for vs in values.values() for v in vs]
        if not allv:
            continue
        log = key == "max_err_last_50s" and min(allv) > 0
        bins = (np.geomspace(min(allv), max(allv) * 1.001, 30) if log
                else np.linspace(min(allv), max(allv) + 1e-9, 30))
        for p, vs in values.items():
            ax.hist(vs, bins=bins, alpha=0.5, label=p)
        if log:
            ax.set_xscale("log")
        ax.set_xlabel(labels[key])
    axes[0].set_ylabel("cases")
    axes[-1].legend(loc="upper left", bbox_to_anchor=(1.02, 1.0))
    fig.tight_layout()
    files.append(out / "histograms.png")
    fig.savefig(files[-1], dpi=110)
    plt.close(fig)
    files += _join_vs_heading(plt, results, profiles, out, options)
    for p in profiles:
        worst = worst_cases(results, p, n_worst)
        fig, (ax_xy, ax_err) = plt.subplots(1, 2, figsize=(11, 4.2))
        for row in worst:
            _, run = case_run(p, row["seed"], row["index"], options)
            label = f"seed {row['seed']} #{row['index']}"
            line, = ax_xy.plot(run.xi[:, 1], run.xi[:, 0], label=label)
            ax_err.semilogy(run.t, np.maximum(run.err, 1e-6), color=line.get_color(), label=label)
        if worst:
            ax_xy.plot(run.xi_r[:, 1], run.xi_r[:, 0], "k--", lw=0.8, label="reference")
        ax_xy.set_xlabel("east [m]")
        ax_xy.set_ylabel("north [m]")
        ax_xy.set_aspect("equal", adjustable="datalim")
        ax_err.set_xlabel("t [s]")
        ax_err.set_ylabel("|ξ̃| [m]")
        ax_err.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0))
        fig.suptitle(f"{p}: worst cases")
        fig.tight_layout()
        files.append(out / f"worst_{p}.png")
        fig.savefig(files[-1], dpi=110)
        plt.close(fig)
    return files

