"""``python -m dacan_jax.report`` on small result folders with known numbers."""

import csv
import json
import subprocess
import sys

import numpy as np
import pytest
import yaml

from dacan_jax.report import episode_curve, trailing_mean_curve
from dacan_jax.stats import bootstrap_ci, compare, iqm, summary, t_interval


def write_result(folder, agent, seed, kills, greedy, experiment="defend_the_center", n_step=1, budget=15_000):
    folder.mkdir(parents=True)
    (folder / "config.yaml").write_text(yaml.safe_dump({"seed": seed, "env": {"scenario": experiment},
                                                         "agent": {"name": agent, "n_step": n_step},
                                                         "train": {"total_steps": budget}}))
    with open(folder / "metrics.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=["kind", "step", "return", "kills"])
        writer.writeheader()
        for i, k in enumerate(kills):
            writer.writerow({"kind": "episode", "step": 100 * (i + 1), "return": k - 1, "kills": k})
    (folder / "evaluation.json").write_text(json.dumps({"checkpoint_step": 100 * len(kills), "kills": {"mean": greedy},
                                                        "return": {"mean": greedy - 1}}))
    (folder / "summary.json").write_text(json.dumps({"agent_steps": 100 * len(kills)}))


def test_iqm_is_the_standard_trimmed_mean():
    from scipy.stats import trim_mean

    assert iqm([10, 1, 3, 2]) == pytest.approx(2.5)  # the middle two of four
    assert iqm([1, 2, 3, 4, 100]) == pytest.approx(3.0)  # int(0.25 * 5) = 1 cut from each end: mean of 2, 3, 4
    assert iqm([16.6, 12.55, 10.45]) == pytest.approx((16.6 + 12.55 + 10.45) / 3)  # 3 seeds: nothing is trimmed
    assert iqm([7.0]) == 7.0
    rng = np.random.default_rng(0)
    for n in (2, 3, 5, 8, 13):
        scores = rng.normal(size=n)
        assert iqm(scores) == pytest.approx(trim_mean(scores, 0.25))


def test_bootstrap_and_t_intervals():
    assert bootstrap_ci(np.array([3.0, 3.0, 3.0]), "mean") == (3.0, 3.0)
    low, high = bootstrap_ci(np.array([1.0, 2.0, 6.0]), "mean")
    assert low == pytest.approx(1.0) and high == pytest.approx(6.0)  # over 3 seeds the percentile interval is their range
    low, high = bootstrap_ci(np.arange(20.0), "iqm")
    assert 5.0 < low < 9.5 < high < 14.0  # around the IQM, within the range
    low, high = t_interval(np.array([2.0, 4.0]))
    assert (low, high) == pytest.approx((3 - 12.7062, 3 + 12.7062))  # t(0.975, 1) s / sqrt(2), s = sqrt(2)
    st = summary([1.0, 2.0, 6.0])
    assert st["mean"] == 3.0 and st["iqm"] == 3.0 and st["std"] == pytest.approx(np.sqrt(7.0))
    assert not st["bootstrap_reliable"] and summary(np.arange(5.0))["bootstrap_reliable"]
    curve = trailing_mean_curve(np.array([10, 20, 30]), np.array([1.0, 2.0, 6.0]), np.array([5, 20, 35]), window=2)
    assert np.isnan(curve[0]) and curve[1] == 1.5 and curve[2] == 4.0
    assert episode_curve(np.array([1.0, 2.0, 6.0]), np.array([1, 3]), window=2).tolist() == [1.0, 4.0]


def test_comparison_tests_by_hand():
    from scipy import stats

    result = compare([4.0, 5.0, 6.0], [1.0, 2.0, 3.0])
    # Welch: t = 3 / sqrt(1/3 + 1/3), df = (2/3)^2 / (2 (1/3)^2 / 2) = 4
    t = 3 / np.sqrt(2 / 3)
    assert result["difference"] == 3.0 and result["welch_t"] == pytest.approx(t)
    assert result["welch_p"] == pytest.approx(2 * stats.t.sf(t, 4))
    # exact permutation: of the 20 splits of the six scores into 3 + 3, two are as far apart as the one observed
    assert result["permutation_p"] == pytest.approx(2 / 20)
    assert np.isnan(compare([1.0], [2.0, 3.0])["welch_p"])
    assert compare([2.0, 2.0], [2.0, 2.0])["permutation_p"] == 1.0


def test_report_cli_groups_seeds_and_writes_table_and_figure(tmp_path):
    write_result(tmp_path / "a_seed0", "dacan", 0, [2] * 150, 5.0)
    write_result(tmp_path / "a_seed1", "dacan", 1, [4] * 150, 7.0)
    write_result(tmp_path / "b_seed0", "dacan", 0, [1] * 150, 1.0, n_step=3)
    write_result(tmp_path / "c_seed0", "hybrid_sac", 0, [3] * 150, 3.0)
    out = tmp_path / "report"
    result = subprocess.run([sys.executable, "-m", "dacan_jax.report", str(tmp_path / "*_seed*"), "--out", str(out),
                             "--group-by", "config", "--no-evaluate"], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    report = json.loads((out / "report.json").read_text())
    defaults = report["defend_the_center | dacan | agent.n_step=1"]
    assert defaults["seeds"] == [0, 1] and defaults["greedy_per_seed"] == [5.0, 7.0]
    assert defaults["greedy"]["mean"] == 6.0 and defaults["greedy"]["iqm"] == 6.0
    assert defaults["greedy"]["mean_bootstrap95"] == pytest.approx([5.0, 7.0])  # two seeds: their range
    assert defaults["episodes"] == [150, 150] and defaults["curve_by_episode"]["mean"][-1] == 3.0
    assert defaults["curve"]["mean"][-1] == 3.0 and defaults["training_last_100"] == [2.0, 4.0]
    assert report["defend_the_center | dacan | agent.n_step=3"]["greedy"]["mean"] == 1.0
    table = (out / "report.md").read_text()
    assert "| defend_the_center | dacan | agent.n_step=1 | 2 | 15,000 | 150 | 5.00, 7.00 | 6.00 [5.00, 7.00]* t [" in table
    assert "fewer than 5 seeds" in table
    assert "| defend_the_center | hybrid_sac | (defaults) | 1 |" in table
    assert (out / "learning_curves_defend_the_center.png").stat().st_size > 10_000
    bad = subprocess.run([sys.executable, "-m", "dacan_jax.report", str(tmp_path / "missing")], capture_output=True,
                         text=True, timeout=60)
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1 and "missing" in bad.stderr


def test_status_tells_finished_running_stopped_and_not_started_runs(tmp_path):
    import os
    import time

    write_result(tmp_path / "done", "dacan", 0, [2] * 150, 5.0)  # 15,000 of 15,000 steps
    write_result(tmp_path / "going", "dacan", 1, [4] * 50, 7.0)  # its log just written
    write_result(tmp_path / "halted", "ddqn", 2, [1] * 80, 1.0)  # its log written 3 h ago
    for name in ("going", "halted"):  # run directories: the steps done are their newest checkpoint's
        (tmp_path / name / "summary.json").unlink()
        (tmp_path / name / "checkpoints" / "4000").mkdir(parents=True)
    with open(tmp_path / "going" / "metrics.csv", newline="") as f:  # 10,000 steps to go at 20 steps/s
        logged = list(csv.DictReader(f))
    with open(tmp_path / "going" / "metrics.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=[*logged[0], "steps_per_s"])
        writer.writeheader()
        writer.writerows(logged + [{"kind": "train", "step": 5000, "steps_per_s": 20.0}])
    write_result(tmp_path / "unsaved", "ddqn", 3, [1] * 30, 1.0)  # stopped before its first checkpoint
    (tmp_path / "unsaved" / "summary.json").unlink()
    old = time.time() - 3 * 3600
    for name in ("halted", "unsaved"):
        os.utime(tmp_path / name / "metrics.csv", (old, old))
    (tmp_path / "queued" / ".hydra").mkdir(parents=True)  # Hydra made the folder; the job never started
    (tmp_path / "multirun.yaml").write_text("{}\n")
    result = subprocess.run([sys.executable, "-m", "dacan_jax.report", "--status", str(tmp_path / "*")],
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    rows = {line.split(" | ")[0].strip("| "): line for line in result.stdout.splitlines()[2:]}
    assert set(rows) == {"done", "going", "halted", "unsaved", "queued"}
    assert "| 15,000 / 15,000 | 150 | kills 2.00 |" in rows["done"] and rows["done"].endswith("| finished |")
    assert "| 4,000 / 15,000 | 50 | kills 4.00 | 0 min ago | running, 20 steps/s, 0.1 h left |" in rows["going"]
    assert rows["halted"].endswith("| 3.0 h ago | stopped (resumes from 4,000) |")
    assert rows["unsaved"].endswith("| 0 / 15,000 | 30 | kills 1.00 | 3.0 h ago | stopped (no checkpoint: starts over) |")
    assert rows["queued"].endswith("| not started |")
    assert not (tmp_path / "report").exists()
    # The report over the same glob leaves out the job that never started and the sweep's files.
    result = subprocess.run([sys.executable, "-m", "dacan_jax.report", str(tmp_path / "*"), "--no-evaluate",
                             "--out", str(tmp_path / "report")], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert result.stderr == f"note: leaving out {tmp_path / 'queued'}: no metrics.csv (a job not started)\n"
    assert "| defend_the_center | ddqn | (defaults) | 2 | 3,000/4,000 |" in result.stdout
    bad = subprocess.run([sys.executable, "-m", "dacan_jax.report", "--status", str(tmp_path / "nothing")],
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and bad.stderr.strip() == f"error: no such run directory: {tmp_path / 'nothing'}"


def test_group_by_name_keeps_a_preset_apart_from_its_agent_and_tests_it_against_the_reference(tmp_path):
    for name, seed, greedy in (("dacan_seed0", 0, 5.0), ("dacan_seed1", 1, 7.0), ("dacan_seed2", 2, 6.0),
                               ("dacan_paper_seed0", 0, 1.0), ("dacan_paper_seed1", 1, 2.0), ("dacan_paper_seed2", 2, 1.5)):
        write_result(tmp_path / name, "dacan", seed, [greedy] * 120, greedy)  # a preset runs under its agent's name
    for seed, greedy in ((0, 6.0), (1, 8.0)):  # an arm set apart by an override, named by it in the config column
        folder = tmp_path / f"dacan_multipass_seed{seed}"
        write_result(folder, "dacan", seed, [greedy] * 120, greedy)
        (folder / "summary.json").write_text(json.dumps({"agent_steps": 12_000, "overrides": [
            "experiment=defend_the_center", "agent=dacan", "agent.multipass=true", f"env.kill_reward={seed}", f"seed={seed}"]}))
    out = tmp_path / "report"
    result = subprocess.run([sys.executable, "-m", "dacan_jax.report", str(tmp_path / "*_seed*"), "--out", str(out),
                             "--group-by", "name", "--no-evaluate"], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    report = json.loads((out / "report.json").read_text())
    assert report["defend_the_center | dacan"]["greedy_per_seed"] == [5.0, 7.0, 6.0]
    assert report["defend_the_center | dacan_paper"]["greedy_per_seed"] == [1.0, 2.0, 1.5]
    assert report["defend_the_center | dacan_multipass | agent.multipass=true"]["greedy_per_seed"] == [6.0, 8.0]
    row, multipass = sorted(report["comparisons"], key=lambda r: r["b"] != "dacan_paper")
    assert row["a"] == "dacan" and row["b"] == "dacan_paper" and row["greedy"]["difference"] == 4.5
    assert multipass["b"] == "dacan_multipass agent.multipass=true" and multipass["greedy"]["difference"] == -1.0
    assert row["greedy"]["permutation_p"] == pytest.approx(2 / 20)  # 3 against 3 seeds: the smallest p there is
    markdown = (out / "report.md").read_text()
    assert "| defend_the_center | dacan_paper | +4.50 |" in markdown
    assert "| defend_the_center | dacan_multipass | agent.multipass=true | 2 |" in markdown
    assert "| defend_the_center | dacan_paper | (defaults) | 3 |" in markdown


def test_status_counts_an_episode_budget(tmp_path):
    for name, episodes in (("done", 3), ("going", 2)):
        write_result(tmp_path / name, "dacan", 0, [1] * episodes, 1.0)
        (tmp_path / name / "summary.json").unlink()
        config = yaml.safe_load((tmp_path / name / "config.yaml").read_text())
        config["train"]["total_episodes"] = 3
        (tmp_path / name / "config.yaml").write_text(yaml.safe_dump(config))
        meta = tmp_path / name / "checkpoints" / str(100 * episodes) / "meta"
        meta.mkdir(parents=True)
        (meta / "metadata").write_text(json.dumps({"env_step": 100 * episodes, "episodes": episodes}))
    result = subprocess.run([sys.executable, "-m", "dacan_jax.report", "--status", str(tmp_path / "*")],
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    rows = {line.split(" | ")[0].strip("| "): line for line in result.stdout.splitlines()[2:]}
    assert "| 300 / 15,000 | 3 / 3 |" in rows["done"] and rows["done"].endswith("| finished |")
    assert "| 200 / 15,000 | 2 / 3 |" in rows["going"] and "running" in rows["going"]
