"""`auv plot LOG`: the figures and metrics of `auv paper`, from an autopilot tick log."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from auv_tools.cli import EXIT_FAILED, EXIT_OK, EXIT_USAGE

COMMANDS = {"plot": "figures and metrics of an autopilot tick log"}

DEFAULT_OUT = Path("out") / "plot"

HELP = """\
Read an autopilot tick log (auv-autopilot --log FILE, format in docs/logs.md), write the
figures of `auv paper` (Figs. 2-6 style) into --out and print the metrics table.
Rows: one vehicle epoch (the last by default: a restarted simulator starts a new one), one row
per state time stamp, and only the rows where the controller was active (armed, mission, no
failsafe), since the others have no reference. --all-rows keeps them in the figures.
With --json, stdout carries exactly one JSON object {name: metrics}.
Exit status 1 if the log has no active rows or the figures cannot be written, 2 if LOG is not a
tick log."""


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("plot", help=COMMANDS["plot"],
                              description=HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("log", type=Path, metavar="LOG", help="tick log written by auv-autopilot --log")
    p.add_argument("--out", type=Path, default=DEFAULT_OUT, metavar="DIR",
                   help=f"directory for the PNG figures (default: {DEFAULT_OUT})")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    p.add_argument("--no-figures", action="store_true", help="only the metrics")
    p.add_argument("--epoch", type=int, default=-1, metavar="N",
                   help="which vehicle epoch of the log (0 = first; default -1 = last)")
    p.add_argument("--all-rows", action="store_true",
                   help="figures include inactive (failsafe, standby) rows; metrics always use active rows")
    p.set_defaults(func=run)


def plot_log(log: Path, out: Path | None, *, epoch: int = -1, all_rows: bool = False) -> tuple[dict, list[Path]]:
    """(metrics, figure files) of one log; `out=None` writes no figures. Raises ValueError on a
    file that is not a tick log or has no active rows, OSError when figures cannot be written."""
    from auv_tools.offline.metrics import json_safe
    from auv_tools.offline.figures import write_paper_figures
    from auv_tools.offline.logs import read_log_record
    from auv_tools.offline.metrics import compute_metrics

    record, summary = read_log_record(log, active_only=True, epoch=epoch)
    if len(record.t) < 2:
        raise ValueError(f"{log}: {summary.active_rows} active row(s) in epoch {epoch} "
                         f"({summary.rows} rows in {summary.epochs} epoch(s)): nothing to score")
    metrics = json_safe(compute_metrics(record))
    files: list[Path] = []
    if out is not None:
        drawn = read_log_record(log, active_only=False, epoch=epoch)[0] if all_rows else record
        files = write_paper_figures({record.name: drawn}, out)
    return metrics, files


def run(args: argparse.Namespace) -> int:
    from rich.console import Console

    from auv_tools.commands.paper import metrics_table

    err = Console(stderr=True)
    try:
        metrics, files = plot_log(args.log, None if args.no_figures else args.out,
                                  epoch=args.epoch, all_rows=args.all_rows)
    except FileNotFoundError:
        err.print(f"auv plot: no such file: {args.log}", highlight=False)
        return EXIT_USAGE
    except ValueError as exc:
        err.print(f"auv plot: {exc}", highlight=False)
        return EXIT_USAGE if "not an AUVLOG" in str(exc) or "lacks the column" in str(exc) else EXIT_FAILED
    except OSError as exc:
        err.print(f"auv plot: cannot write figures to {args.out}: {exc.strerror or exc}", highlight=False)
        return EXIT_FAILED
    if files:
        err.print(f"{len(files)} figures in {args.out}", highlight=False)
    if args.json:
        sys.stdout.write(json.dumps({metrics["name"]: metrics}, allow_nan=False) + "\n")
    else:
        Console().print(metrics_table({metrics["name"]: metrics}))
    return EXIT_OK
