"""Unit tier: the figures are judged by their data — every plotted series is the run's own —
and by their names and titles (the paper's figure numbers), not by the size of a PNG."""

from __future__ import annotations

import numpy as np

from autopilot.geometry import euler_to_quat
from auv_tools.offline.closed_loop import RunRecord
from auv_tools.offline.figures import FIGURES, paper_figures, write_paper_figures

RNG = np.random.default_rng(7)


def record(name: str, n: int = 1500, dt: float = 0.01) -> RunRecord:
    """A run with distinct, recognisable series (no flight needed to test the drawing)."""
    t = np.arange(n) * dt
    xi = np.column_stack([np.sin(t), np.cos(t), 0.1 * t]) + RNG.normal(size=(n, 3))
    xi_r = np.column_stack([np.sin(t), np.cos(t), 0.1 * t])
    angles = 0.3 * np.sin(np.column_stack([t, 2 * t, 0.5 * t]))
    q = np.array([euler_to_quat(*a) for a in angles])
    return RunRecord(name=name, t=t, xi=xi, xi_r=xi_r, q=q, V=RNG.normal(size=(n, 3)),
                     Omega=RNG.normal(size=(n, 3)), thrust=RNG.uniform(-200, 200, n),
                     torque=RNG.uniform(-160, 160, (n, 3)), flags=np.zeros((n, 4), np.int8),
                     diag=np.zeros((n, 23)), thrust_max=200.0, torque_max=np.array([160.0, 150.0, 140.0]))


def lines(ax):
    return [(np.asarray(line.get_xdata(), float), np.asarray(line.get_ydata(), float)) for line in ax.get_lines()]


def test_every_series_is_the_runs_own():
    run = record("paper")
    figs = {kind: draw(run) for kind, draw in FIGURES.items()}
    traj = figs["trajectory"].axes[0].get_lines()
    assert np.array_equal(np.array(traj[0].get_data_3d()), run.xi.T)
    assert np.array_equal(np.array(traj[1].get_data_3d()), run.xi_r.T)
    for i, ax in enumerate(figs["position"].axes):
        (tx, x), (tr, r) = lines(ax)
        assert np.array_equal(tx, run.t) and np.array_equal(x, run.xi[:, i]) and np.array_equal(r, run.xi_r[:, i])
    lin, log = figs["error"].axes
    drawn = lines(lin)
    for i in range(3):
        assert np.array_equal(drawn[i][1], run.xi[:, i] - run.xi_r[:, i])
    assert np.array_equal(drawn[3][1], run.err), "the black line is |ξ̃|"
    assert np.array_equal(lines(log)[0][1], np.maximum(run.err, 1e-6))
    for i, ax in enumerate(figs["euler"].axes):
        assert np.allclose(lines(ax)[0][1], np.degrees(run.euler[:, i]), atol=1e-12)
    signals = [run.thrust] + [run.torque[:, i] for i in range(3)]
    limits = [run.thrust_max, *run.torque_max]
    for ax, values, limit in zip(figs["inputs"].axes, signals, limits):
        applied, upper, lower = lines(ax)
        assert np.array_equal(applied[1], values)
        assert np.all(upper[1] == limit) and np.all(lower[1] == -limit), "dashed lines at the actuator limits"


def test_paper_figures_carry_the_papers_numbers_and_compare_the_first_ten_seconds():
    runs = {"paper": record("proposed"), "simple": record("simple")}
    figs = paper_figures(runs)
    numbered = {name for name in figs if name.startswith("fig")}
    assert numbered == {"fig2_trajectory_paper.png", "fig3_position_paper.png", "fig4_error_paper.png",
                        "fig5_euler_paper.png", "fig6_inputs_paper.png", "fig7_error_simple.png",
                        "fig8_euler_simple.png"}, sorted(figs)
    assert figs["fig4_error_paper.png"]._suptitle.get_text().startswith("Fig. 4 (proposed controller")
    comparison = figs["attitude_first10s_comparison.png"].axes[0]
    (t_a, roll_a), (t_b, roll_b) = lines(comparison)
    assert t_a.max() <= 10.0 and len(t_a) == int(np.sum(runs["paper"].t <= 10.0))
    assert np.allclose(roll_a, np.degrees(runs["paper"].euler[runs["paper"].t <= 10.0, 0]), atol=1e-12)


def test_written_files_are_the_figures(tmp_path):
    from matplotlib.image import imread

    files = write_paper_figures({"tuned": record("tuned")}, tmp_path)
    assert sorted(f.name for f in files) == sorted(f"{kind}_tuned.png" for kind in FIGURES)
    image = imread(files[0])
    assert image.ndim == 3 and image.shape[0] > 100 and image.shape[1] > 100, "a real image"
    assert write_paper_figures({"empty": record("empty", n=0)}, tmp_path / "none") == [], "no samples, no figures"


def test_join_time_by_heading_bins_the_cases_and_counts_those_that_never_joined(tmp_path):
    from auv_tools.offline.campaign import CampaignOptions, _join_vs_heading, join_time_by_heading
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    def row(profile, heading, t, converged=True):
        return {"profile": profile, "heading_offset_deg": heading, "settle_time_0p1": t, "converged": converged}

    results = [row("tuned", 5.0, 30.0), row("tuned", -25.0, 32.0), row("tuned", 170.0, 50.0),
               row("tuned", -180.0, 55.0), row("paper", 100.0, None, False), row("paper", -95.0, 60.0)]
    table = {(r["profile"], r["heading_lo_deg"]): r for r in join_time_by_heading(results)}
    assert table["tuned", 0.0]["cases"] == 2 and table["tuned", 0.0]["worst_s"] == 32.0
    assert table["tuned", 150.0]["cases"] == 2 and table["tuned", 150.0]["median_s"] == 55.0, "±180° is in the last bin"
    assert table["paper", 90.0]["converged"] == 1 and table["paper", 90.0]["never"] == 1
    assert table["paper", 90.0]["worst_s"] is None, "a case that never joined is the worst"
    files = _join_vs_heading(plt, results, ["tuned", "paper"], tmp_path, CampaignOptions(heading_offset_deg=180.0))
    assert [f.name for f in files] == ["join_vs_heading.csv", "join_vs_heading.png"]
