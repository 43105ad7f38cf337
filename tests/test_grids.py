"""The experiment grids under experiments/ (fig3.sh, fig4.sh, platform.sh, deadly_corridor_ablation.sh,
deadly_corridor_combined.sh, deadly_corridor_200k.sh): a bad lane is one line and exit 2 before any folder is made,
every training a lane starts composes and validates, a run with a summary is skipped without starting Python, and one
with a checkpoint resumes to the lane's budget; corridor.py, which reads where a run's Deadly Corridor episodes end;
table.py's rows; and constant_policy.py, the floor of a policy that learns nothing."""

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

EXPERIMENTS = Path(__file__).resolve().parents[1] / "experiments"
GRIDS = ["fig3.sh", "fig4.sh", "platform.sh", "deadly_corridor_ablation.sh", "deadly_corridor_combined.sh",
         "deadly_corridor_200k.sh"]


LANES = {"deadly_corridor_ablation.sh": "A|B|C|D|E", "deadly_corridor_200k.sh": "A|B|C|D|E|F|G|H|I|J|K|L|M|N|O|P|Q"}  # the others have lanes A and B


@pytest.mark.parametrize("script", GRIDS)
@pytest.mark.parametrize("lane", [[], ["Z"], ["a"], ["A B"]])
def test_a_bad_lane_is_one_line_and_makes_nothing(script, lane, tmp_path):
    env = {**os.environ, "RUNS": str(tmp_path / "runs"), "RESULTS": str(tmp_path / "results")}
    out = subprocess.run(["bash", str(EXPERIMENTS / script), *lane], capture_output=True, text=True, env=env)
    assert out.returncode == 2
    assert out.stdout == ""
    valid = LANES.get(script, "A|B")
    assert out.stderr.strip().splitlines() == [f"usage: bash {EXPERIMENTS / script} {valid} (got lane '{''.join(lane)}')"]
    assert not (tmp_path / "runs").exists() and not (tmp_path / "results").exists()


def recording_python(tmp_path):
    """The environment for a grid script whose ``python`` appends its arguments to ``tmp_path/calls`` and fails, so
    that nothing trains, with RUNS and RESULTS under ``tmp_path`` and no ARMS or SEEDS from the caller's shell."""
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    (bin_dir / "python").write_text(f'#!/usr/bin/env bash\necho "$*" >> {tmp_path / "calls"}\nexit 1\n')
    (bin_dir / "python").chmod(0o755)
    inherited = {k: v for k, v in os.environ.items() if k not in ("ARMS", "SEEDS")}
    return {**inherited, "PATH": f"{bin_dir}:{os.environ['PATH']}",
            "RUNS": str(tmp_path / "runs"), "RESULTS": str(tmp_path / "results")}


@pytest.mark.parametrize("script", GRIDS)
def test_every_run_of_every_lane_composes_and_validates(script, tmp_path):
    """Each training a grid starts (every lane, with a ``python`` that records its arguments and fails, so that nothing
    trains) composes and passes the trainer's own checks: an arm with a misspelt override fails here, not after the
    lane's earlier runs have trained for hours."""
    from dacan_jax import config as config_lib
    from dacan_jax.train import check_composition, prepare_argv

    env = recording_python(tmp_path)
    for lane in LANES.get(script, "A|B").split("|"):
        out = subprocess.run(["bash", str(EXPERIMENTS / script), lane], capture_output=True, text=True, env=env)
        assert out.returncode in (0, 1) and "usage:" not in out.stderr, out.stderr  # 1: the last (fake) training failed
    trainings = [line.split()[2:] for line in (tmp_path / "calls").read_text().splitlines()
                 if line.startswith("-m dacan_jax.train ")]
    assert len(trainings) >= 4
    jobs = {tuple(a for a in args if not a.startswith(("hydra.run.dir=", "seed="))) for args in trainings}
    for job in sorted(jobs):
        cfg = check_composition(prepare_argv(list(job)))
        config_lib.validate(cfg)  # raises ValueError naming the bad value


def run_lane(tmp_path, budget, runs):
    """``runs`` (lane.sh's ``run`` lines) in lane A of a probe grid, with a ``python`` that records its arguments and
    fails, so that nothing trains; returns the shell's output and the recorded calls."""
    script = (f'. {EXPERIMENTS / "lane.sh"}; EXPERIMENT=probe EVAL_EPISODES=3 BUDGET=({budget}); '
              f'grid probe_grid A; {runs}')
    out = subprocess.run(["bash", "-c", script], capture_output=True, text=True, env=recording_python(tmp_path),
                         cwd=tmp_path)
    calls = tmp_path / "calls"
    return out, calls.read_text().splitlines() if calls.exists() else []


def test_a_run_with_a_summary_is_skipped_and_the_lane_goes_on(tmp_path):
    """lane.sh's run: a finished run (its summary.json) is skipped without starting Python; the next one starts."""
    (tmp_path / "results" / "done_seed0").mkdir(parents=True)
    (tmp_path / "results" / "done_seed0" / "summary.json").write_text("{}")
    out, calls = run_lane(tmp_path, "train.total_steps=10", 'run done_seed0 seed=0; run next_seed1 seed=1; echo "rc=$?"')
    assert f"skipping done_seed0: {tmp_path / 'results'}/done_seed0/summary.json exists" in out.stdout
    assert out.stdout.strip().endswith("rc=1")  # the failed training is the run's status; evaluate never ran
    assert calls == [f"-m dacan_jax.train experiment=probe seed=1 train.total_steps=10 "
                     f"hydra.run.dir={tmp_path / 'runs'}/next_seed1"]
    assert (tmp_path / "runs").is_dir()


def test_arms_restricts_a_lane_to_the_arms_it_names(tmp_path):
    """lane.sh's run with ARMS="rgb default": the other arms are skipped without starting Python, whatever their seed."""
    lines = "run default_seed2 seed=2; run kill_reward_100_seed2 seed=2; run rgb_seed2 env.rgb=true seed=2"
    out, calls = run_lane(tmp_path, "train.total_steps=10", f'ARMS="rgb default"; {lines}')
    assert "skipping kill_reward_100_seed2: not in ARMS" in out.stdout
    assert [call.split()[-1] for call in calls] == [f"hydra.run.dir={tmp_path / 'runs'}/default_seed2",
                                                  f"hydra.run.dir={tmp_path / 'runs'}/rgb_seed2"]


def test_seeds_restricts_a_lane_to_the_seeds_it_names(tmp_path):
    """lane.sh's run with SEEDS="2": runs of other seeds are skipped without starting Python (seed 12 is not seed 2)."""
    lines = "run rgb_seed0 seed=0; run rgb_seed12 seed=12; run rgb_seed2 seed=2"
    out, calls = run_lane(tmp_path, "train.total_steps=10", f'SEEDS=2; {lines}')
    assert "skipping rgb_seed0: not in SEEDS" in out.stdout and "skipping rgb_seed12: not in SEEDS" in out.stdout
    assert [call.split()[-1] for call in calls] == [f"hydra.run.dir={tmp_path / 'runs'}/rgb_seed2"]


def test_a_run_with_a_checkpoint_resumes_to_the_lanes_budget(tmp_path):
    """lane.sh's run: a run folder with a checkpoint goes on from it, to the lane's budget (a run made with a smaller
    one, such as the ablation's 100,000 steps, goes on to 200,000)."""
    (tmp_path / "runs" / "half_seed0" / "checkpoints" / "100").mkdir(parents=True)
    _, calls = run_lane(tmp_path, "train.total_steps=200", "run half_seed0 seed=0")
    assert calls == [f"-m dacan_jax.train resume={tmp_path / 'runs'}/half_seed0 train.total_steps=200"]


def test_a_run_with_a_best_checkpoint_is_evaluated_at_it_too_before_its_summary(tmp_path):
    """lane.sh's run: where the run folder holds best/ (train.eval_every_steps), the newest checkpoint and then the
    best one are evaluated, and the summary comes last; with a ``python`` that succeeds, every call is made."""
    run_dir = tmp_path / "runs" / "evals_seed0"
    (run_dir / "checkpoints" / "100").mkdir(parents=True)
    (run_dir / "best" / "60").mkdir(parents=True)
    env = recording_python(tmp_path)
    (tmp_path / "bin" / "python").write_text(f'#!/usr/bin/env bash\necho "$*" >> {tmp_path / "calls"}\n')
    script = f'. {EXPERIMENTS / "lane.sh"}; EXPERIMENT=probe EVAL_EPISODES=3 BUDGET=(train.total_steps=100); ' \
             f'grid probe_grid A; run evals_seed0 seed=0'
    subprocess.run(["bash", "-c", script], capture_output=True, text=True, env=env, cwd=tmp_path, check=True)
    assert (tmp_path / "calls").read_text().splitlines() == [
        f"-m dacan_jax.train resume={run_dir} train.total_steps=100",
        f"-m dacan_jax.evaluate run={run_dir} episodes=3",
        f"-m dacan_jax.evaluate run={run_dir} checkpoint=best episodes=3",
        f"experiments/summarise.py {run_dir} evals_seed0 {tmp_path / 'results'}"]


def test_corridor_reads_deaths_the_vest_and_positions_from_the_last_episodes(tmp_path):
    """corridor.py --last 4: of the last four episode rows (the train row and the first episode are not read),
    two died, one reached the vest (return > 1,500), and they ended at x = 150, 450, 450 and 1,250; one
    of the three greedy episodes reached the vest."""
    fields = ["kind", "step", "return", "kills", "length", "health", "position_x"]
    rows = [["episode", 10, 2400, 6, 90, 50, 1300],  # before the last four: not read
            ["train", 20, "", "", "", "", ""],
            ["episode", 30, 50, 0, 10, 0, 150], ["episode", 40, 350, 2, 30, -5, 450],
            ["episode", 50, 450, 1, 40, 20, 450], ["episode", 60, 1900, 5, 80, 30, 1250]]
    with open(tmp_path / "metrics.csv", "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(fields)
        writer.writerows(rows)
    per_episode = [{"return": r, "length": 30, "kills": 2.0} for r in (100.0, 400.0, 2200.0)]
    (tmp_path / "evaluation.json").write_text(json.dumps({"per_episode": per_episode}))
    out = subprocess.run([sys.executable, str(EXPERIMENTS / "corridor.py"), "--last", "4", str(tmp_path)],
                         capture_output=True, text=True, check=True)
    row = out.stdout.strip().splitlines()[-1]
    assert row == (f"| {tmp_path.name} | 4 | 50.0% | 40.0 | 2.00 | 400 | 25.0% | 0:25% 400:50% 1200:25% "
                   f"| 900.00 | 400 | 1 of 3 |")


def test_table_averages_seeds_per_arm_and_lists_each_run(tmp_path):
    """table.py: one row per arm (the folder name less _seedN) with the mean and sample std over its seeds;
    --runs: one row per run, a run without its greedy evaluation shown with dashes; --best: the runs with a best
    checkpoint's evaluation, its row beside the last checkpoint's."""
    def summary(run, seed, greedy_return, kills, evaluated=True):
        s = {"run": run, "seed": seed, "agent_steps": 1000, "episodes": 1234, "wall_time_s": 100.0 + seed,
             "agent_steps_per_s": 10.0, "last_100_episodes": {"mean_return": 50.0 + seed, "mean_kills": kills}}
        if evaluated:
            s["greedy_evaluation"] = {"return": {"mean": greedy_return, "std": 5.0}, "kills": {"mean": kills},
                                      "length": {"mean": 30.0}}
        (tmp_path / run).mkdir()
        (tmp_path / run / "summary.json").write_text(json.dumps(s))
        return str(tmp_path / run)

    runs = [summary("arm_seed0", 0, 100.0, 1.0), summary("arm_seed1", 1, 300.0, 3.0),
            summary("other_seed0", 0, 0.0, 0.0, evaluated=False)]
    table = subprocess.run([sys.executable, str(EXPERIMENTS / "table.py"), *runs[:2]],
                           capture_output=True, text=True, check=True).stdout.strip().splitlines()
    assert table[-1] == "| arm | 2 | 1,000 | 2.00 ± 1.41 | s0: 1.00, s1: 3.00 | 200.00 ± 141.42 | 2.00 ± 1.41 | 100 | 10.0 |"
    rows = subprocess.run([sys.executable, str(EXPERIMENTS / "table.py"), "--runs", *runs],
                          capture_output=True, text=True, check=True).stdout.strip().splitlines()
    assert rows[2:] == ["| `arm_seed0` | 1,234 | 100 | 100.00 ± 5.00 | 1.00 | 30.0 | 50.0 |",
                        "| `arm_seed1` | 1,234 | 101 | 300.00 ± 5.00 | 3.00 | 30.0 | 51.0 |",
                        "| `other_seed0` | 1,234 | 100 | - | - | - | 50.0 |"]
    with_best = json.loads((tmp_path / "arm_seed1" / "summary.json").read_text())
    with_best["greedy_evaluation"]["checkpoint_step"] = 1000
    with_best["best_checkpoint_evaluation"] = {"checkpoint_step": 600, "validation_return": 350.0,
                                               "return": {"mean": 320.0, "std": 4.0}, "kills": {"mean": 3.5}}
    (tmp_path / "arm_seed1" / "summary.json").write_text(json.dumps(with_best))
    best = subprocess.run([sys.executable, str(EXPERIMENTS / "table.py"), "--best", *runs],
                          capture_output=True, text=True, check=True).stdout.strip().splitlines()
    assert best[2:] == ["| `arm_seed1` | 1,000 | 300.00 ± 5.00 | 3.00 | 600 | 350.00 | 320.00 ± 4.00 | 3.50 |"]


def test_constant_policy_plays_each_skill_on_the_real_engine():
    """Walking straight ahead on Deadly Corridor: on Doom's easiest skill the player gets further along the
    corridor, on the same engine seeds, than on the scenario's Nightmare; an action the scenario lacks is refused."""
    script = str(EXPERIMENTS / "constant_policy.py")
    out = subprocess.run([sys.executable, script, "--action", "Walk", "--skills", "1", "5", "--episodes", "2"],
                         capture_output=True, text=True, check=True)
    rows = out.stdout.strip().splitlines()
    assert len(rows) == 4 and rows[0].startswith("| deadly_corridor, Walk straight ahead, skill |")
    easy, nightmare = ([c.strip() for c in row.strip("|").split("|")] for row in rows[2:])
    assert easy[0] == "1" and nightmare[0] == "5"
    assert float(easy[1].split(" ± ")[0]) > float(nightmare[1].split(" ± ")[0]) + 200
    for args, message in ((["--action", "Jump"], "unknown discrete action 'Jump'; valid discrete actions: NoOp, Shoot, Walk, WalkAndShoot, Run, RunAndShoot, WalkBackward, StrafeLeft, StrafeRight, RunLeftAndShoot, RunRightAndShoot, Use"),
                          (["--skills", "6"], "--skills=6; valid: 1, 2, 3, 4, 5")):
        bad = subprocess.run([sys.executable, script, *args], capture_output=True, text=True)
        assert bad.returncode == 2 and bad.stderr.strip().splitlines() == [f"error: {message} (Doom's skill levels)"
                                                                          if "skills" in message else f"error: {message}"]
