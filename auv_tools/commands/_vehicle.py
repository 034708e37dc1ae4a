"""What every vehicle-facing `auv` command shares: --connect/--timeout, opening the link and
waiting for the vehicle, progress bars on stderr, and turning failures into exit codes
(1 the vehicle refused or did not answer, 2 bad arguments, files or connection strings)."""

from __future__ import annotations

import argparse
import os
import sys
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Callable

from autopilot.argtypes import positive_float
from auv_tools.cli import EXIT_FAILED, EXIT_OK, EXIT_USAGE
from auv_tools.gcs import DEFAULT_URL

if TYPE_CHECKING:
    from auv_tools.gcs.client import GcsClient


class _Stderr:
    """The commands' stderr. A line is written as it is; rich, which costs more to import than
    the whole command otherwise does (docs/BENCHMARKS.md, "Command start-up"), is loaded only
    for a spinner or a progress bar, and from then on every line goes through its console, so
    it stays above a live display."""

    _console = None

    @property
    def console(self):
        if _Stderr._console is None:
            from rich.console import Console

            _Stderr._console = Console(stderr=True, highlight=False, soft_wrap=True)
        return _Stderr._console

    def print(self, text: str, *, markup: bool = False) -> None:
        if _Stderr._console is not None or markup:
            self.console.print(text, markup=markup)
        else:
            sys.stderr.write(text + "\n")
            sys.stderr.flush()

    def status(self, text: str):
        return self.console.status(text)


stderr = _Stderr()


def add_link_options(p: argparse.ArgumentParser, timeout: float = 5.0) -> None:
    p.add_argument("--connect", default=DEFAULT_URL, metavar="URL",
                   help=f"pymavlink connection to the vehicle (default {DEFAULT_URL}, where the autopilot's "
                        "default --gcs link sends); also udpout:HOST:PORT, tcp:HOST:PORT, /dev/ttyUSB0,57600")
    p.add_argument("--timeout", type=positive_float, default=timeout, metavar="S",
                   help=f"seconds to wait for the vehicle and for each answer (default {timeout:g})")
    p.add_argument("--sysid", type=int, default=1, metavar="ID", help="the vehicle's MAVLink system id (default 1)")
    p.add_argument("--signing-key", type=Path, metavar="FILE",
                   help="sign with the key in FILE (64 hex digits or a passphrase; owner-readable only), as the "
                        "autopilot's --signing-key; default: $AUV_SIGNING_KEY if set, else unsigned")


def signing_key(args: argparse.Namespace) -> bytes | None:
    """The key of --signing-key FILE (or $AUV_SIGNING_KEY FILE); ValueError naming the file."""
    from autopilot.links.gcs.signing import load_key

    path = args.signing_key or (Path(os.environ["AUV_SIGNING_KEY"]) if os.environ.get("AUV_SIGNING_KEY") else None)
    return load_key(path) if path is not None else None


def open_client(args: argparse.Namespace) -> GcsClient:
    """The client, once the vehicle's HEARTBEAT has been seen (GcsError otherwise)."""
    from auv_tools.gcs.client import GcsClient

    client = GcsClient(args.connect, target_system=args.sysid, timeout=args.timeout, signing_key=signing_key(args))
    try:
        client.wait_heartbeat(while_slow=(lambda: stderr.status(f"waiting for the vehicle on {args.connect}"))
                              if sys.stderr.isatty() else None)
    except BaseException:
        client.close()
        raise
    return client


def run_guarded(name: str, body: Callable[[], int]) -> int:
    """Run a command body; failures become one sentence on stderr and the exit code."""
    from auv_tools.gcs.client import GcsError, LinkError

    try:
        return body()
    except (LinkError, ValueError) as exc:                  # MissionFileError is a ValueError
        stderr.print(f"auv {name}: {exc}", markup=False)
        return EXIT_USAGE
    except GcsError as exc:
        stderr.print(f"auv {name}: {exc}", markup=False)
        return EXIT_FAILED
    except OSError as exc:
        stderr.print(f"auv {name}: {exc.filename or ''}: {exc.strerror or exc}", markup=False)
        return EXIT_FAILED


def with_vehicle(name: str, args: argparse.Namespace, action: Callable[[GcsClient], int | None]) -> int:
    """Open the link, wait for the vehicle, run `action(client)`, close; exit code."""
    def body():
        with open_client(args) as client:
            code = action(client)
            return EXIT_OK if code is None else code
    return run_guarded(name, body)


@contextmanager
def progress_bar(description: str):
    """A rich progress bar on stderr; yields a (done, total) callback."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    with Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                  console=stderr.console, transient=not sys.stderr.isatty()) as bar:
        task = bar.add_task(description, total=None)

        def update(done: int, total: int) -> None:
            bar.update(task, completed=done, total=total)

        yield update
