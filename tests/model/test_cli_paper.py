"""Model tier: `auv paper` as the operator runs it (its `main`, in this process), a short scenario.

A 20 s run of both controllers checks the JSON contract (one object on stdout), that the
transient looks like the paper's (error shrinking, thrust saturated most of the time), that
the figures are written under the paper's numbers (their data is tests/unit/test_figures.py's),
and that a bad configuration stops with status 2 naming the key.
`--controller` takes every profile (paper, tuned, simple, baseline, all); results and figures
are keyed by profile name, `proposed`/`both` being the older names of paper/paper+simple.
"""

from __future__ import annotations

import contextlib
import io
import json
from dataclasses import dataclass

import pytest

from autopilot.config import DEFAULT_AUTOPILOT
from auv_tools.cli import main
INITIAL_ERROR_M = 26.9   # |ξ(0) − ξ_r(0)| = |[−20, 15, 10]|
METRIC_KEYS = ("err_norm_at", "settle_time_0p5", "settle_time_0p1", "max_roll_deg",
               "max_roll_deg_after_10s", "thrust_saturated_s", "torque_saturated_s",
               "euler_total_variation_10s_deg", "rms_err_last_50s")
FIGURES = ("fig2_trajectory_paper.png", "fig3_position_paper.png", "fig4_error_paper.png",
           "fig5_euler_paper.png", "fig6_inputs_paper.png", "fig7_error_simple.png",
           "fig8_euler_simple.png", "attitude_first10s_comparison.png")


@dataclass
class Run:
    returncode: int
    stdout: str
    stderr: str


def _auv(capsys, *args: str) -> Run:
    """`auv ARGS` in this process: the exit status, stdout and stderr, as a shell would see them."""
    capsys.readouterr()
    try:
        code = main(list(args))
    except SystemExit as exc:            # argparse refuses the arguments
        code = exc.code
    out = capsys.readouterr()
    return Run(code, out.out, out.err)


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper")
    stdout = io.StringIO()
    with contextlib.redirect_stdout(stdout):
        code = main(["paper", "--duration", "20", "--json", "--controller", "both", "--out", str(out)])
    assert code == 0, f"auv paper exited with {code}"
    return json.loads(stdout.getvalue()), out


def test_json_holds_both_controllers_with_every_metric(short_run):
    results, _ = short_run
    assert set(results) == {"paper", "simple"}
    for name, metrics in results.items():
        missing = [k for k in METRIC_KEYS if k not in metrics]
        assert not missing, f"{name}: metrics missing from the JSON: {missing}"
        assert set(metrics["err_norm_at"]) == {"20", "40", "60", "100", "200"}
        assert len(metrics["torque_saturated_s"]) == 3
        assert metrics["diverged"] is False


def test_short_transient_matches_the_paper(short_run):
    results, _ = short_run
    for name, metrics in results.items():
        err20 = metrics["err_norm_at"]["20"]
        assert err20 is not None and err20 < INITIAL_ERROR_M, (
            f"{name}: |ξ̃| at 20 s should be below the initial {INITIAL_ERROR_M} m, got {err20}")
        assert metrics["err_norm_at"]["40"] is None, f"{name}: a 20 s run has no error at 40 s"
        assert metrics["thrust_saturated_s"] > 15.0, (
            f"{name}: thrust should saturate for most of the first 20 s (Fig. 6), "
            f"got {metrics['thrust_saturated_s']} s")
        assert 0.0 <= metrics["max_roll_deg_after_10s"] <= metrics["max_roll_deg"] < 90.0


def test_figures_are_written_under_the_papers_numbers(short_run):
    from matplotlib.image import imread

    _, out = short_run
    for name in FIGURES:
        path = out / name
        assert path.exists(), f"figure {name} was not written to {out}"
        assert imread(path).ndim == 3, f"{name} is not an image"


def test_bad_config_exits_2_naming_file_and_key(tmp_path, capsys):
    text = DEFAULT_AUTOPILOT.read_text(encoding="utf-8")
    lines = [("k_p1 = -1.0" if line.split("=")[0].strip() == "k_p1" else line) for line in text.splitlines()]
    bad = tmp_path / "bad_autopilot.toml"
    bad.write_text("\n".join(lines) + "\n", encoding="utf-8")
    proc = _auv(capsys, "paper", "--config", str(bad), "--duration", "1", "--json", "--no-figures")
    assert proc.returncode == 2, f"expected exit 2 on a bad config, got {proc.returncode}:\n{proc.stderr}"
    assert proc.stdout == "", f"nothing belongs on stdout on error, got {proc.stdout!r}"
    assert str(bad) in proc.stderr and "gains.k_p1" in proc.stderr, proc.stderr


def test_bad_argument_exits_2(capsys):
    proc = _auv(capsys, "paper", "--duration", "-5")
    assert proc.returncode == 2
    assert "--duration" in proc.stderr


def test_one_profile_by_name_tuned(capsys):
    proc = _auv(capsys, "paper", "--controller", "tuned", "--duration", "20", "--json", "--no-figures")
    assert proc.returncode == 0, f"auv paper --controller tuned exited with {proc.returncode}:\n{proc.stderr}"
    results = json.loads(proc.stdout)
    assert list(results) == ["tuned"], f"wanted only the tuned profile's metrics, got {list(results)}"
    m = results["tuned"]
    assert m["diverged"] is False and not [k for k in METRIC_KEYS if k not in m]
    assert m["err_norm_at"]["20"] < INITIAL_ERROR_M, f"tuned: |ξ̃| at 20 s {m['err_norm_at']['20']}"


def test_all_gives_the_four_profiles(tmp_path, capsys):
    from matplotlib.image import imread

    proc = _auv(capsys, "paper", "--controller", "all", "--duration", "10", "--json", "--out", str(tmp_path))
    assert proc.returncode == 0, f"auv paper --controller all exited with {proc.returncode}:\n{proc.stderr}"
    results = json.loads(proc.stdout)
    assert list(results) == ["paper", "tuned", "simple", "baseline"], list(results)
    for name, m in results.items():
        assert m["diverged"] is False, f"{name} diverged in 10 s"
        assert m["err_norm_at"]["20"] is None and m["max_roll_deg"] < 90.0
    for name in ("fig2_trajectory_paper.png", "error_tuned.png", "fig7_error_simple.png", "error_baseline.png",
                 "attitude_first10s_comparison.png"):
        assert imread(tmp_path / name).ndim == 3, f"figure {name} missing or not an image"


def test_proposed_is_the_paper_profile(capsys):
    proc = _auv(capsys, "paper", "--controller", "proposed", "--duration", "2", "--json", "--no-figures")
    assert proc.returncode == 0, proc.stderr
    assert list(json.loads(proc.stdout)) == ["paper"]
