"""`auv demo --plan`: the operator's path end to end — two processes, the mission uploaded,
armed, switched to AUTO and started over the autopilot's MAVLink GCS link — as a user runs it;
then `auv plot` of its log, whose figures must draw the log's own series."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from autopilot.runtime.tick_log import read_tick_log
from auv_tools.offline.figures import error_figure, paper_figures
from auv_tools.offline.logs import read_log_record

ROOT = Path(__file__).resolve().parents[2]
AUV = Path(sys.executable).parent / "auv"
# The ground station works on the wall clock while the vehicle runs at full speed, so AUTO
# starts some 30–60 s of vehicle time in (later on a loaded machine); the box mission then
# settles within about 25 s. 160 s leaves the last 50 s after the transient on any machine.
DURATION = 160.0


def test_demo_flies_an_uploaded_mission_through_the_gcs_link(tmp_path):
    out = tmp_path / "demo"
    proc = subprocess.run(
        [str(AUV), "demo", "--plan", str(ROOT / "config" / "missions" / "box.toml"),
         "--scenario", str(ROOT / "config" / "scenarios" / "calm.toml"), "--speed", "max",
         "--duration", f"{DURATION:g}", "--out", str(out), "--json", "--no-figures"],
        capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert proc.returncode == 0, f"auv demo --plan exited {proc.returncode}; stderr tail:\n{proc.stderr[-3000:]}"
    metrics = json.loads(proc.stdout)
    (run,) = metrics.values()
    assert not run["diverged"], "the mission flight diverged"
    assert run["max_err_last_50s"] < 0.1, (
        f"wanted the vehicle on the mission's reference within 0.1 m over the last 50 s, "
        f"got {run['max_err_last_50s']:.3f} m")
    events = [line.removeprefix("auv-autopilot: ") for line in (out / "autopilot.log").read_text().splitlines()
              if line.startswith("auv-autopilot: ")]
    steps = ["armed (STANDBY): set a mode or start the mission", "mode STANDBY -> AUTO", "mission item 1 reached"]
    seen = [events.index(step) if step in events else None for step in steps]
    assert None not in seen and seen == sorted(seen), \
        f"wanted the autopilot to log {steps} in that order; its events were:\n" + "\n".join(events)

    log = out / "run.auvlog"
    plots = tmp_path / "plots"
    plot = subprocess.run([str(AUV), "plot", str(log), "--out", str(plots), "--json"],
                          capture_output=True, text=True, timeout=180, cwd=tmp_path)
    assert plot.returncode == 0, f"auv plot exited {plot.returncode}: {plot.stderr[-2000:]}"
    (replotted,) = json.loads(plot.stdout).values()
    assert abs(replotted["max_err_last_50s"] - run["max_err_last_50s"]) < 1e-9, (
        "auv plot of the demo's log should give the demo's own metrics: "
        f"{replotted['max_err_last_50s']} vs {run['max_err_last_50s']}")

    record, _ = read_log_record(log)
    assert sorted(p.name for p in plots.glob("*.png")) == sorted(paper_figures({record.name: record})), \
        "auv plot writes the figures of the log's record"
    _, cols = read_tick_log(log)
    active = cols["active"] == 1.0
    tracking = np.column_stack([cols[c][active] - cols[f"{c}_r"][active] for c in ("x", "y", "z")])
    t, norm = error_figure(record).axes[0].get_lines()[3].get_data()
    assert np.array_equal(t, cols["t"][active]), "the error figure is drawn at the log's time stamps"
    assert np.allclose(norm, np.linalg.norm(tracking, axis=1), rtol=0, atol=1e-12), \
        "the error figure's |ξ̃| is the log's own ξ − ξ_r"
