"""SITL tier: a campaign's other execution paths start processes — two local workers, a Dask
LocalCluster, `auv campaign --workers 2` end to end — and give exactly the in-process results."""

from __future__ import annotations

import json

from auv_tools.offline.campaign import CampaignOptions, run_campaign, summarize, tasks

SHORT = CampaignOptions(duration=12.0)      # short cases: the execution paths, not the figures


def test_two_workers_give_the_in_process_results():
    task_list = tasks(["tuned", "baseline"], 5, range(2), SHORT)
    local = run_campaign(task_list, workers=1)
    pooled = run_campaign(task_list, workers=2)
    assert [(r["profile"], r["index"]) for r in pooled] == [(t[0], t[2]) for t in task_list]
    for a, b in zip(local, pooled):
        assert a == b, f"case {a['profile']} #{a['index']} differs between one process and two workers"
    s = summarize(local)
    assert set(s) == {"tuned", "baseline"} and s["tuned"]["cases"] == 2


def test_dask_local_cluster_runs_a_case():
    import distributed  # a runtime dependency (pyproject): its absence must fail, not skip
    task_list = tasks(["tuned"], 5, [0], SHORT)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        remote = run_campaign(task_list, dask_address=cluster.scheduler_address)
    assert remote == run_campaign(task_list, workers=1)


def test_auv_campaign_end_to_end(tmp_path, capsys):
    from auv_tools.cli import main

    code = main(["campaign", "--runs", "2", "--seed", "3", "--profile", "tuned", "--profile", "baseline",
                 "--workers", "2", "--duration", "12", "--out", str(tmp_path), "--json"])
    assert code == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out["summary"]) == {"tuned", "baseline"}
    assert (tmp_path / "results.csv").read_text().count("\n") == 1 + 4, "CSV: a header and one row per case"
    for png in ("histograms.png", "worst_tuned.png", "worst_baseline.png"):
        assert (tmp_path / png).stat().st_size > 1000, f"{png} missing or empty"
