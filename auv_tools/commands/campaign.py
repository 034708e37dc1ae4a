"""`auv campaign`: randomised robustness campaigns of controller profiles (auv_tools.offline.campaign).

Local processes by default, a Dask cluster with --dask ADDRESS; a progress bar with an ETA on
stderr; a table (or --json summary) on stdout; CSV of every case and PNG figures in --out.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

from rich.console import Console
from rich.markup import escape
from rich.progress import (BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn,
                           TimeRemainingColumn)
from rich.table import Table as RichTable

from autopilot.argtypes import bounded_float, fraction, nonneg_float, positive_float, positive_int
from autopilot.config.profiles import PROFILE_NAMES
from auv_tools.cli import EXIT_FAILED, EXIT_OK, EXIT_USAGE
from auv_tools.commands._run import add_loop_option, add_run_files, loop_note, resolve_run_files

COMMANDS = {"campaign": "randomised robustness campaign of controller profiles"}

DEFAULT_OUT = Path("out") / "campaign"
CURRENT_MAX = 2.0
"""m/s: above this the current outruns the vehicle (its top speed is about 2.4 m/s)."""

HELP = """\
Run N randomised cases per controller profile: each mass, inertia, added-mass and damping
entry scaled independently (±--model-error), an ocean current of up to --current-max m/s in
any direction (optionally slowly varying), initial position, heading and attitude offsets
(drawn after the others, so a seed keeps its vehicles, currents and headings). Case i of
seed S is the same on any machine and with any number of workers (--only i reruns it).
stdout: a table per profile, or with --json exactly one JSON object {"summary": ..., "files": ...}.
Exit status 0 when the campaign ran (failing cases are results: see the summary), 1 with
--strict if any case did not converge or files could not be written, 2 on bad arguments."""


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("campaign", help=COMMANDS["campaign"],
                              description=HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--runs", type=positive_int, default=20, metavar="N", help="cases per profile (default 20)")
    p.add_argument("--seed", type=int, default=0, metavar="S", help="campaign seed (default 0)")
    p.add_argument("--first", type=int, default=0, metavar="I", help="index of the first case (default 0)")
    p.add_argument("--only", type=int, metavar="I", help="run case I of the seed alone (reproduce one case)")
    p.add_argument("--profile", action="append", choices=PROFILE_NAMES, metavar="NAME",
                   help=f"profile, repeatable ({', '.join(PROFILE_NAMES)}; default: tuned)")
    par = p.add_mutually_exclusive_group()
    par.add_argument("--workers", type=positive_int, metavar="K",
                     help=f"local worker processes (default: all cores, {os.cpu_count()}); 1 runs in-process")
    par.add_argument("--dask", metavar="ADDRESS", help="run on the Dask scheduler at ADDRESS (tcp://host:8786)")
    p.add_argument("--out", type=Path, default=DEFAULT_OUT, metavar="DIR",
                   help=f"directory for results.csv and the figures (default: {DEFAULT_OUT})")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    p.add_argument("--no-figures", action="store_true", help="do not write PNG figures")
    p.add_argument("--strict", action="store_true", help="exit 1 if any case did not converge")
    p.add_argument("--model-error", type=fraction, default=0.3, metavar="E",
                   help="relative model error of each entry (default 0.3: ±30 %%)")
    p.add_argument("--current-max", type=bounded_float(0.0, CURRENT_MAX, "m/s"), default=0.3, metavar="V",
                   help=f"largest ocean current, m/s, at most {CURRENT_MAX:g} (default 0.3)")
    p.add_argument("--varying-current", action="store_true", help="slowly varying current (periods 100–300 s)")
    p.add_argument("--position-offset", type=nonneg_float, default=5.0, metavar="M",
                   help="radius of the initial position offset ball, m (default 5)")
    p.add_argument("--heading-offset", type=bounded_float(0.0, 180.0, "deg"), default=10.0, metavar="DEG",
                   help="largest initial heading offset, deg, up to 180: any heading (default 10)")
    p.add_argument("--attitude-offset", type=bounded_float(0.0, 60.0, "deg"), default=0.0, metavar="DEG",
                   help="initial roll and pitch each uniform in ±DEG, at most 60 (default 0: level)")
    p.add_argument("--duration", type=positive_float, metavar="S", help="simulated seconds (default: the scenario's)")
    p.add_argument("--mission", type=Path, metavar="FILE",
                   help="fly this trajectory mission (config/missions/*.toml, as auv-autopilot --mission) "
                        "instead of the scenario's reference; the scenario still gives the start and current")
    add_run_files(p)
    add_loop_option(p)
    p.set_defaults(func=run)


def _cell(value, fmt="{:.3g}") -> str:
    return "never" if value is None else fmt.format(value)


def summary_table(name: str, s: dict) -> RichTable:
    table = RichTable(title=f"{escape(name)}: {s['converged']}/{s['cases']} converged, "
                            f"{s['loss_of_control']} lost control")
    for col in ("figure", "median", "90 %", "worst", "never"):
        table.add_column(col, justify="left" if col == "figure" else "right")
    labels = {"settle_time_0p5": "stays within 0.5 m after [s]", "settle_time_0p1": "stays within 0.1 m after [s]",
              "max_err_last_50s": "max |ξ̃|, last 50 s [m]", "max_roll_deg": "max |roll| [deg]",
              "iae": "∫|ξ̃| dt [m·s]"}
    for key, st in s["figures"].items():
        table.add_row(escape(labels.get(key, key)), _cell(st["median"]), _cell(st["p90"]), _cell(st["worst"]),
                      str(st["never"]))
    return table


def run(args: argparse.Namespace) -> int:
    from autopilot.config.profiles import load_profile
    from auv_tools.offline.campaign import (CampaignOptions, loop_notes, run_campaign, summarize, tasks, write_csv,
                                            write_figures)

    err = Console(stderr=True)
    resolve_run_files(args)
    profiles = list(dict.fromkeys(args.profile or ["tuned"]))
    for name in profiles:
        load_profile(name, args.config, args.profile_dir)       # bad files fail here, with file and key
    if args.mission is not None:
        from autopilot.mission.trajectory_file import load_trajectory_mission
        load_trajectory_mission(args.mission)                   # likewise for the mission file
    options = CampaignOptions(
        model_error=args.model_error, current_max=args.current_max, varying_current=args.varying_current,
        position_offset=args.position_offset, heading_offset_deg=args.heading_offset,
        attitude_offset_deg=args.attitude_offset, duration=args.duration,
        scenario=str(args.scenario), vehicle=str(args.vehicle), config=str(args.config),
        profile_dir=str(args.profile_dir), mission=None if args.mission is None else str(args.mission),
        per_tick=args.per_tick)
    indices = [args.only] if args.only is not None else range(args.first, args.first + args.runs)
    task_list = tasks(profiles, args.seed, indices, options)
    workers = args.workers or os.cpu_count() or 1
    where = f"Dask cluster {args.dask}" if args.dask else f"{workers} local worker{'s' * (workers > 1)}"
    err.print(f"{len(task_list)} cases ({', '.join(profiles)}; seed {args.seed}) on {where}", highlight=False)
    for name, fallback in loop_notes(profiles, args.seed, indices[0], options).items():
        err.print(f"{name}: {loop_note(fallback)}", highlight=False)

    start = time.perf_counter()
    columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TextColumn("lost {task.fields[lost]}"),
               TimeElapsedColumn(), TextColumn("ETA"), TimeRemainingColumn())
    with Progress(*columns, console=err, transient=False) as progress:
        bar = progress.add_task("cases", total=len(task_list), lost=0)
        lost = [0]

        def on_result(row):
            lost[0] += row["loss_of_control"]
            progress.update(bar, advance=1, lost=lost[0])

        try:
            results = run_campaign(task_list, workers=1 if args.only is not None else workers,
                                   dask_address=args.dask, on_result=on_result)
        except OSError as exc:
            err.print(f"auv campaign: cannot reach the workers: {exc}", highlight=False)
            return EXIT_USAGE if args.dask else EXIT_FAILED
    elapsed = time.perf_counter() - start
    summary = summarize(results)
    files = []
    try:
        files.append(str(write_csv(results, args.out / "results.csv")))
        if not args.no_figures:
            with err.status("writing figures (rerunning the worst cases)"):
                files += [str(f) for f in write_figures(results, args.out, options)]
    except OSError as exc:
        err.print(f"auv campaign: cannot write results to {args.out}: {exc.strerror or exc}", highlight=False)
        return EXIT_FAILED
    err.print(f"{len(task_list)} cases in {elapsed:.1f} s ({len(task_list) / elapsed * 60:.0f} cases/min); "
              f"results in {args.out}", highlight=False)
    if args.json:
        sys.stdout.write(json.dumps({"seed": args.seed, "elapsed_s": elapsed, "summary": summary, "files": files},
                                    allow_nan=False) + "\n")
    else:
        out = Console()
        for name, s in summary.items():
            out.print(summary_table(name, s))
            for f in s["failing"]:
                out.print(f"  failing: seed {f['seed']} case {f['index']}: {escape(f['reason'])}", highlight=False)
    if args.strict and any(s["converged"] < s["cases"] for s in summary.values()):
        return EXIT_FAILED
    return EXIT_OK
