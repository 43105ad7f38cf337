"""The trainer through its real command line, on the real engine, in a subprocess."""

import csv
import json
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from dacan_jax.checkpointing import checkpoint_steps
from dacan_jax.envs.factory import environment
from dacan_jax.evaluate import load_run
from dacan_jax.loop import TEST_SEED, greedy_episodes

TINY = ["train.learning_starts=64", "buffer.capacity=1500", "train.log_every_updates=10", "train.batch_size=16"]


def run_train(*args, timeout=240):
    return subprocess.run([sys.executable, "-m", "dacan_jax.train", *args], capture_output=True, text=True, timeout=timeout)


def evaluate_one_episode(run_dir, step):
    """``evaluate`` on the run's newest checkpoint, one episode: it exits 0 and writes that step's summary."""
    evaluation = subprocess.run([sys.executable, "-m", "dacan_jax.evaluate", f"run={run_dir}", "episodes=1"],
                                capture_output=True, text=True, timeout=300)
    assert evaluation.returncode == 0, evaluation.stderr[-2000:]
    summary = json.loads((run_dir / "evaluation" / f"step_{step}.json").read_text())
    assert summary["episodes"] == 1 and summary["per_episode"][0]["length"] > 0
    return evaluation


def read_rows(run_dir):
    with open(run_dir / "metrics.csv") as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module", params=["defend_the_center", "deadly_corridor"])
def tiny_run(request, tmp_path_factory):
    """A 300-step run through the real CLI on the real engine, shared by the tests below."""
    experiment = request.param
    run_dir = tmp_path_factory.mktemp(experiment) / "run"
    result = run_train(f"experiment={experiment}", "train.total_steps=300", "checkpoint.every_steps=200",
                       *TINY, f"hydra.run.dir={run_dir}")
    return experiment, run_dir, result


def test_tiny_training_run_writes_metrics_checkpoint_and_plot(tiny_run):
    experiment, run_dir, result = tiny_run
    assert result.returncode == 0, result.stderr[-2000:]
    rows = read_rows(run_dir)
    assert list(rows[0].keys())[:7] == ["kind", "step", "wall_time", "episode", "return", "kills", "length"]
    episodes = [r for r in rows if r["kind"] == "episode"]
    train_rows = [r for r in rows if r["kind"] == "train"]
    assert episodes and all(int(r["length"]) > 0 for r in episodes)
    assert train_rows and all(float(r["steps_per_s"]) > 0 and r["critic_loss"] for r in train_rows)
    assert sorted(int(p.name) for p in (run_dir / "checkpoints").iterdir()) == [200, 300]
    assert (run_dir / "learning_curve.png").stat().st_size > 10_000
    events = list((run_dir / "tensorboard").glob("events.out.tfevents.*"))
    assert len(events) == 1 and events[0].stat().st_size > 1000
    assert (run_dir / ".hydra" / "config.yaml").exists()
    assert f"scenario: {experiment}" in (run_dir / ".hydra" / "config.yaml").read_text()
    assert "done: 300 steps" in result.stdout


def test_evaluations_in_training_keep_the_best_checkpoint_and_leave_the_run_as_it_was(tiny_run, tmp_path):
    """``train.eval_every_steps=100``: the tiny Deadly Corridor run again with greedy evaluations at steps 100, 200
    and 300 (2 episodes each, on the validation seeds) logs an eval row for each and keeps in ``best/`` the
    checkpoint of the highest; ``evaluate checkpoint=best`` on those seeds replays that mean. The training episodes are
    the run's without evaluations, step for step; resumed to 400 steps it evaluates once more."""
    experiment, plain_dir, plain = tiny_run
    if experiment != "deadly_corridor":
        pytest.skip("one scenario is enough")
    assert plain.returncode == 0, plain.stderr[-2000:]
    run_dir = tmp_path / "run"
    result = run_train(f"experiment={experiment}", "train.total_steps=300", "checkpoint.every_steps=200", *TINY,
                       "train.eval_every_steps=100", "train.eval_episodes=2", f"hydra.run.dir={run_dir}")
    assert result.returncode == 0, result.stderr[-2000:]
    rows = read_rows(run_dir)
    evals = [r for r in rows if r["kind"] == "eval"]
    assert [int(r["step"]) for r in evals] == [100, 200, 300]
    assert all(float(r["length"]) > 0 and r["return_std"] != "" for r in evals)
    episodes = [(r["step"], r["return"], r["kills"]) for r in rows if r["kind"] == "episode"]
    assert episodes == [(r["step"], r["return"], r["kills"]) for r in read_rows(plain_dir) if r["kind"] == "episode"]
    best_row = max(evals, key=lambda r: float(r["return"]))  # the first of equal means: a tie saves nothing new
    best_step = int(best_row["step"])
    assert sorted(p.name for p in (run_dir / "best").iterdir()) == [str(best_step)]
    assert f"best validation return {float(best_row['return']):.2f} at step {best_step}" in result.stdout
    evaluation = subprocess.run([sys.executable, "-m", "dacan_jax.evaluate", f"run={run_dir}", "checkpoint=best",
                                 "episodes=2", "seed=20000"], capture_output=True, text=True, timeout=300)
    assert evaluation.returncode == 0, evaluation.stderr[-2000:]
    summary = json.loads((run_dir / "evaluation" / f"best_step_{best_step}.json").read_text())
    assert summary["checkpoint"] == "best" and summary["checkpoint_step"] == best_step
    assert summary["return"]["mean"] == pytest.approx(float(best_row["return"]), rel=1e-5)
    assert summary["validation_return"] == pytest.approx(float(best_row["return"]), rel=1e-5)
    evaluate_one_episode(run_dir, 300)  # the newest checkpoint's, as a grid's lane evaluates first
    subprocess.run([sys.executable, str(Path(__file__).parents[1] / "experiments" / "summarise.py"), str(run_dir), "evals", str(tmp_path / "results")],
                   capture_output=True, text=True, timeout=120, check=True)
    summarised = json.loads((tmp_path / "results" / "evals" / "summary.json").read_text())
    assert summarised["greedy_evaluation"]["checkpoint_step"] == 300
    assert summarised["best_checkpoint_evaluation"]["checkpoint_step"] == best_step
    assert summarised["best_checkpoint_evaluation"]["return"] == summary["return"]

    result = run_train(f"resume={run_dir}", "train.total_steps=400")
    assert result.returncode == 0, result.stderr[-2000:]
    evals = [r for r in read_rows(run_dir) if r["kind"] == "eval"]
    assert [int(r["step"]) for r in evals] == [100, 200, 300, 400]
    best_step = int(max(evals, key=lambda r: float(r["return"]))["step"])
    assert sorted(p.name for p in (run_dir / "best").iterdir()) == [str(best_step)]

    # Resumed from a step that is an evaluation step without its row (here: the run without evaluations, at 300,
    # as a stop during that evaluation leaves it), the run evaluates the restored state first: the row the run with
    # evaluations logged at 300, digit for digit; then on to 400.
    copy = tmp_path / "plain"
    shutil.copytree(plain_dir, copy)
    result = run_train(f"resume={copy}", "train.total_steps=400", "train.eval_every_steps=100", "train.eval_episodes=2")
    assert result.returncode == 0, result.stderr[-2000:]
    redone = [r for r in read_rows(copy) if r["kind"] == "eval"]
    assert [int(r["step"]) for r in redone] == [300, 400]
    assert (redone[0]["return"], redone[0]["kills"]) == (evals[2]["return"], evals[2]["kills"])


def experiment_script_rows(script: str, *args: str) -> list[str]:
    """The stdout lines of ``experiments/<script>`` run with ``args``, which must exit 0."""
    out = subprocess.run([sys.executable, str(Path(__file__).parents[1] / "experiments" / script), *args],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    return out.stdout.strip().splitlines()


def assert_one_line_errors(script: str, cases) -> None:
    """``experiments/<script>`` with each case's arguments exits 2 with one stderr line that starts with its message."""
    for args, message in cases:
        bad = subprocess.run([sys.executable, str(Path(__file__).parents[1] / "experiments" / script), *args],
                             capture_output=True, text=True, timeout=120)
        lines = bad.stderr.strip().splitlines()
        assert bad.returncode == 2 and len(lines) == 1 and lines[0].startswith(message), bad.stderr[-1000:]


def test_opening_reads_a_runs_greedy_episodes_first_steps(tiny_run, tmp_path):
    """experiments/opening.py on the tiny run: one row with its checkpoint's step, the first discrete actions by
    name, and the health after them; a bad count or a folder without a checkpoint is one line, exit 2."""
    experiment, run_dir, _ = tiny_run
    if experiment != "deadly_corridor":
        pytest.skip("one scenario is enough")
    rows = experiment_script_rows("opening.py", str(run_dir), "--episodes", "2", "--steps", "3")
    assert len(rows) == 3 and "health after 3 steps" in rows[0]
    cells = [c.strip() for c in rows[2].strip("|").split("|")]
    assert cells[0] == "run" and cells[1] == "300"
    assert all(a in ("NoOp", "Shoot", "WalkAndShoot", "Walk") for s in cells[3].split("; ") for a in s.split(", "))
    assert 0 <= float(cells[4].split()[0]) <= 100
    assert_one_line_errors("opening.py", (([str(run_dir), "--steps", "0"], "error: --steps=0; it must be >= 1"),
                                          ([str(tmp_path)], f"error: run={str(tmp_path)!r} has no checkpoint")))


def test_actions_counts_a_runs_greedy_discrete_actions_by_corridor_bin(tiny_run, tmp_path):
    """experiments/actions.py on the tiny run: one row with its checkpoint's step, shares of the discrete actions by
    name that sum to 100%, and bins whose step counts sum to the greedy episodes' steps (what evaluate counts on the
    same seeds); a bad bin or a folder without a checkpoint is one line, exit 2."""
    experiment, run_dir, _ = tiny_run
    if experiment != "deadly_corridor":
        pytest.skip("one scenario is enough")
    rows = experiment_script_rows("actions.py", str(run_dir), "--episodes", "2", "--bin", "100")
    assert len(rows) == 3 and "position_x bin of 100" in rows[0]
    cells = [c.strip() for c in rows[2].strip("|").split("|")]
    assert cells[0] == "run" and cells[1] == "300"
    shares = [part.rsplit(" ", 1) for part in cells[3].split(", ")]
    assert all(name in ("NoOp", "Shoot", "WalkAndShoot", "Walk") for name, _ in shares)
    assert 98 <= sum(int(share.rstrip("%")) for _, share in shares) <= 102  # rounded to whole percents
    bins = [b.split(": ") for b in cells[4].split("; ")]
    assert all(int(x) % 100 == 0 for x, _ in bins)
    steps = sum(int(rest.rsplit("(", 1)[1].rstrip(")")) for _, rest in bins)
    run = load_run(run_dir)  # the same two greedy episodes in this process, as evaluate plays them
    env = environment(run.config.env, TEST_SEED).make(TEST_SEED)
    try:
        played, _ = greedy_episodes(env, run.agent, run.state, 2, seed=TEST_SEED)
    finally:
        env.close()
    assert steps == sum(p["length"] for p in played)
    assert float(cells[2]) == pytest.approx(np.mean([p["return"] for p in played]), abs=0.006)
    button, mean, _, std = cells[5].split(" ")  # n = 1: the turn
    assert button == "TURN_LEFT_RIGHT_DELTA" and -1 <= float(mean) <= 1 and 0 <= float(std) <= 1
    assert_one_line_errors("actions.py", (([str(run_dir), "--bin", "0"], "error: --bin=0; it must be >= 1"),
                                          ([str(tmp_path)], f"error: run={str(tmp_path)!r} has no checkpoint")))


def video_stream(path) -> str:
    """The container's description of its video stream, as ffmpeg reads it (``Video: h264 (High) ...``)."""
    import imageio_ffmpeg

    probe = subprocess.run([imageio_ffmpeg.get_ffmpeg_exe(), "-hide_banner", "-i", str(path)], capture_output=True, text=True)
    line = next(line for line in probe.stderr.splitlines() if "Video:" in line)
    return line[line.index("Video:"):]


def test_evaluate_prints_statistics_and_writes_them_with_a_video(tiny_run):
    import cv2

    _, run_dir, _ = tiny_run
    result = subprocess.run([sys.executable, "-m", "dacan_jax.evaluate", f"run={run_dir}", "episodes=2", "video=true"],
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-2000:]
    lines = result.stdout.splitlines()
    assert lines[0].startswith("evaluating dacan on ") and "at step 300, 2 greedy episodes" in lines[0]
    assert lines[1].split() == ["mean", "std", "min", "max"]
    assert [line.split()[0] for line in lines[2:5]] == ["return", "kills", "length"]
    summary = json.loads((run_dir / "evaluation" / "step_300.json").read_text())
    assert summary["episodes"] == 2 and summary["checkpoint_step"] == 300
    returns = [e["return"] for e in summary["per_episode"]]
    assert summary["return"]["mean"] == pytest.approx(np.mean(returns))
    assert summary["return"]["min"] == min(returns) and summary["return"]["max"] == max(returns)
    assert set(summary["kills"]) == {"mean", "std", "min", "max"}
    assert summary["run"] == run_dir.name and summary["video"] == "evaluation/step_300.mp4"  # no machine's paths
    video = cv2.VideoCapture(str(run_dir / "evaluation" / "step_300.mp4"))
    fourcc = int(video.get(cv2.CAP_PROP_FOURCC)).to_bytes(4, "little").decode().lower()
    assert fourcc in ("avc1", "h264"), fourcc  # H.264, which browsers play (mp4v, MPEG-4 part 2, they do not)
    assert video_stream(run_dir / "evaluation" / "step_300.mp4").startswith("Video: h264")
    assert "yuv420p" in video_stream(run_dir / "evaluation" / "step_300.mp4")
    frames = 0
    while True:
        ok, frame = video.read()
        if not ok:
            break
        frames += 1
        assert frame.shape == (120, 160, 3)
    assert frames == summary["video_frames"] == summary["per_episode"][0]["length"] + 1  # reset frame + one per step


def test_a_policy_file_plays_as_its_run_did_and_a_file_that_does_not_fit_is_one_line(tiny_run, tmp_path):
    """``python -m dacan_jax.policy`` keeps what acting reads; ``evaluate policy=`` plays it with no run beside
    it and gets the run's own greedy episodes (same seed)."""
    experiment, run_dir, _ = tiny_run
    policy = tmp_path / "policy.npz"
    result = subprocess.run([sys.executable, "-m", "dacan_jax.policy", f"run={run_dir}", f"out={policy}"],
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-2000:]
    with np.load(policy, allow_pickle=False) as archive:  # loads without pickle: opening it runs no code
        meta = json.loads(str(archive["__meta__"]))
        stored = [k for k in archive.files if k != "__meta__"]
    assert meta["agent"] == "dacan" and meta["experiment"] == experiment and meta["step"] == 300
    assert meta["config"]["env"]["scenario"] == experiment and meta["provenance"][0]["seeding"] == 2
    names = [n for n, keep in zip(meta["parameters"], meta["stored"]) if not keep]
    assert len(stored) == sum(meta["stored"]) and names and all(n.startswith(".critic['heads']") for n in names)
    assert not any("optimizer" in n or "target" in n for n in meta["parameters"])
    played = subprocess.run([sys.executable, "-m", "dacan_jax.evaluate", f"policy={policy}", "episodes=1",
                             f"out={tmp_path / 'played'}"], capture_output=True, text=True, timeout=300)
    assert played.returncode == 0, played.stderr[-2000:]
    from_run = subprocess.run([sys.executable, "-m", "dacan_jax.evaluate", f"run={run_dir}", "episodes=1"],
                              capture_output=True, text=True, timeout=300)
    assert from_run.returncode == 0, from_run.stderr[-2000:]
    assert json.loads((tmp_path / "played" / "evaluation.json").read_text())["per_episode"] == \
        json.loads((run_dir / "evaluation" / "step_300.json").read_text())["per_episode"]

    # The same file with a config whose network has other shapes (3 stacked frames, not 4): one line, exit 2.
    meta["config"]["env"]["frame_stack"] = 3
    with np.load(policy, allow_pickle=False) as archive:
        arrays = {k: archive[k] for k in stored}
    wrong = tmp_path / "wrong.npz"
    np.savez_compressed(wrong, __meta__=np.array(json.dumps(meta)), **arrays)
    bad = subprocess.run([sys.executable, "-m", "dacan_jax.evaluate", f"policy={wrong}", "episodes=1"],
                         capture_output=True, text=True, timeout=300)
    assert bad.returncode == 2
    lines = [line for line in bad.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith(f"error: policy file {wrong}: parameter .critic['torso']"), bad.stderr
    assert "has shape (8, 8, 4, 32) float32" in lines[0] and "needs (8, 8, 3, 32) float32" in lines[0]


def test_evaluate_a_named_checkpoint_as_gif(tiny_run):
    from PIL import Image

    experiment, run_dir, _ = tiny_run
    if experiment != "defend_the_center":
        pytest.skip("the gif path is the same for every experiment; one is enough")
    result = subprocess.run([sys.executable, "-m", "dacan_jax.evaluate", f"run={run_dir}", "episodes=1", "checkpoint=200",
                             "video=true", "video_format=gif"], capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-2000:]
    assert "at step 200" in result.stdout.splitlines()[0]
    assert Image.open(run_dir / "evaluation" / "step_200.gif").n_frames > 1


def test_evaluate_at_another_doom_skill_writes_its_own_file(tiny_run):
    """``doom_skill=1``: the greedy episodes play Doom's skill 1, into step_300_skill1.json beside the run's own."""
    experiment, run_dir, _ = tiny_run
    if experiment != "deadly_corridor":
        pytest.skip("one scenario is enough; the engine's skill change is tests/test_env.py's")
    result = subprocess.run([sys.executable, "-m", "dacan_jax.evaluate", f"run={run_dir}", "episodes=1", "doom_skill=1"],
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-2000:]
    assert result.stdout.splitlines()[0].endswith("at step 300, 1 greedy episodes at Doom's skill 1")
    summary = json.loads((run_dir / "evaluation" / "step_300_skill1.json").read_text())
    assert summary["doom_skill"] == 1 and summary["episodes"] == 1 and summary["checkpoint_step"] == 300
    assert f"wrote {run_dir / 'evaluation' / 'step_300_skill1.json'}" in result.stdout


@pytest.mark.parametrize(
    "args, message",
    [
        (["episodes=0"], "episodes=0; it must be a positive integer"),
        (["doom_skill=6"], "doom_skill=6; valid: 1, 2, 3, 4, 5 (Doom's skill levels)"),
        (["doom_skill=hard"], "doom_skill='hard'; it must be an integer"),
        (["checkpoint=7"], "checkpoint=7 is not in"),
        (["video=maybe"], "video='maybe'; valid: true, false"),
        (["frames=3"], "unknown argument 'frames=3'; valid: run=..., policy=..., episodes=..."),
        (["policy=x"], "give one of run=RUN_DIR"),
        (["out=somewhere"], "out= goes with policy="),
        (["checkpoint=best"], "holds no checkpoint (a run saves one with train.eval_every_steps > 0)"),
    ],
)
def test_evaluate_bad_input_is_one_line_and_non_zero(tmp_path, args, message):
    run_dir = tmp_path / "run"
    (run_dir / "checkpoints" / "100").mkdir(parents=True)
    result = subprocess.run([sys.executable, "-m", "dacan_jax.evaluate", f"run={run_dir}", *args],
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 2
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: ") and message in lines[0], result.stderr[-1500:]


def test_evaluate_a_run_without_checkpoint_is_one_line(tmp_path):
    result = subprocess.run([sys.executable, "-m", "dacan_jax.evaluate", f"run={tmp_path}"], capture_output=True, text=True, timeout=120)
    assert result.returncode == 2
    assert result.stderr.strip() == f"error: run={str(tmp_path)!r} has no checkpoint (expected {tmp_path / 'checkpoints'}/<step>/)"


def test_sigterm_then_resume_continues_the_step_counter(tmp_path):
    """The first part runs with ``train.overlap=true`` (acting on a second CPU device), the resumed without."""
    run_dir = tmp_path / "agent=dacan,seed=0"  # named as a multirun's job: '=' and ',' in the path
    cmd = [sys.executable, "-m", "dacan_jax.train", "experiment=defend_the_center", "train.total_steps=100000",
           "checkpoint.every_steps=100000", "train.overlap=true", *TINY, f"hydra.run.dir='{run_dir}'"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 180
    while time.time() < deadline:  # wait until it is learning
        if (run_dir / "metrics.csv").exists() and any(r["kind"] == "train" for r in read_rows(run_dir)):
            break
        time.sleep(0.5)
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 143, err[-2000:]
    assert "train.overlap: acting on cpu:1 while cpu:0 updates" in out
    stopped_at = max(int(p.name) for p in (run_dir / "checkpoints").iterdir())
    assert 64 < stopped_at < 100000
    assert f"stopped by SIGTERM at step {stopped_at}; checkpoint saved in {run_dir / 'checkpoints' / str(stopped_at)}. " \
           f"Resume with: python -m dacan_jax.train resume={run_dir}\n" in out
    episodes_before = [r for r in read_rows(run_dir) if r["kind"] == "episode"]

    result = run_train(f"resume={run_dir}", f"train.total_steps={stopped_at + 150}")  # as the line says
    assert result.returncode == 0, result.stderr[-2000:]
    assert result.stdout.splitlines()[0] == f"resuming {run_dir} from checkpoint step {stopped_at}, writing on into it"
    assert f"done: {stopped_at + 150} steps" in result.stdout
    rows = read_rows(run_dir)
    train_steps = [int(r["step"]) for r in rows if r["kind"] == "train"]
    assert train_steps == sorted(train_steps) and train_steps[-1] > stopped_at  # continued, not restarted
    episodes = [r for r in rows if r["kind"] == "episode"]
    assert [int(r["episode"]) for r in episodes] == list(range(1, len(episodes) + 1))
    assert len(episodes) >= len(episodes_before)
    # The last-100 means go on over the episodes logged before the stop, not only the resumed ones.
    assert f"mean return of the last {min(100, len(episodes))} episodes" in result.stdout
    assert max(int(p.name) for p in (run_dir / "checkpoints").iterdir()) == stopped_at + 150


def test_sigkill_then_resume_continues_from_the_last_checkpoint(tmp_path):
    run_dir = tmp_path / "run"
    cmd = [sys.executable, "-m", "dacan_jax.train", "experiment=defend_the_center", "train.total_steps=100000",
           "checkpoint.every_steps=100", *TINY, f"hydra.run.dir={run_dir}"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.time() + 180
        while time.time() < deadline and max(checkpoint_steps(run_dir), default=0) < 200:
            time.sleep(0.2)
        time.sleep(0.7)  # part-way between checkpoints, or inside a write
    finally:
        proc.send_signal(signal.SIGKILL)  # its engine is ended by the watchdog (tests/test_faults.py)
        proc.wait(timeout=60)
    last = max(checkpoint_steps(run_dir))
    assert last >= 200

    result = run_train(f"resume={run_dir}", f"train.total_steps={last + 100}")
    assert result.returncode == 0, result.stderr[-2000:]
    assert result.stdout.splitlines()[0] == f"resuming {run_dir} from checkpoint step {last}, writing on into it"
    assert f"done: {last + 100} steps" in result.stdout
    rows = read_rows(run_dir)
    episodes = [r for r in rows if r["kind"] == "episode"]
    # What the killed run logged after its last checkpoint is replaced by what the resumed run did.
    assert [int(r["episode"]) for r in episodes] == list(range(1, len(episodes) + 1))
    steps_logged = [int(r["step"]) for r in rows]
    assert steps_logged == sorted(steps_logged) and steps_logged[-1] <= last + 100


@pytest.mark.parametrize(
    "args, message",
    [
        (["experiment=defend_the_centre"], "unknown experiment 'defend_the_centre'; valid choices: deadly_corridor, "
                                           "deadly_corridor_continuous, deadly_corridor_continuous_run, defend_the_center, gymnasium, platform"),
        (["experiment=deadly_corridor_continuous", "agent=ddpg"], "agent=ddpg maps its actions onto turns and buttons and cannot walk"),
        (["experiment=deadly_corridor_continuous", "env.num_continuous=1", "env.continuous_buttons=[JUMP_DELTA]"],
         "unknown continuous button 'JUMP_DELTA'; valid: TURN_LEFT_RIGHT_DELTA, LOOK_UP_DOWN_DELTA,"),
        (["experiment=deadly_corridor_continuous", "env.max_move_forward_backward=0"], "max_move_forward_backward=0.0; it must be a positive"),
        (["experiment=deadly_corridor", "env.max_turn_degrees=5"],
         "discretised_turns [-8.0, 8.0] must be non-zero and within +-max_turn_degrees=5.0 (env.discretised_turns=null for"),
        (["agent=sac"], "unknown agent 'sac'; valid choices: dacan, dacan_paper, ddpg, ddpg_paper, ddqn, ddqn_paper, hybrid_sac,"),
        (["train.total_steps=0"], "train.total_steps=0; it must be a positive integer"),
        (["train.learning_starts=500", "train.total_steps=100"], "train.learning_starts=500 is larger than train.total_steps=100"),
        (["train.batch_size=64", "buffer.capacity=32"], "train.batch_size=64 is larger than buffer.capacity=32"),
        (["resume=/nonexistent/run"], "resume='/nonexistent/run' has no checkpoint"),
        (["env.frame_skip=0"], "frame_skip=0; it must be a positive integer"),
        (["train.total_steps=many"], "train.total_steps='many': Value 'many' of type 'str' could not be converted to Integer"),
        (["train.totl_steps=5"], "unknown key 'train.totl_steps'; valid keys in train: total_steps, total_episodes, learning_starts,"),
        (["agent.noise.kind=pink"], "unknown noise kind 'pink'; valid kinds: simplex, gaussian, ou"),
        (["logger=mlflow"], "logger='mlflow'; valid: tensorboard, wandb"),
        (["train.total_episodes=0"], "train.total_episodes=0; it must be a positive integer (or null: no episode budget)"),
        (["train.eval_every_steps=-1"], "train.eval_every_steps=-1; it must be >= 0 (0: no evaluation in training)"),
        (["train.eval_episodes=0", "train.eval_every_steps=100"], "train.eval_episodes=0; it must be a positive integer"),
        (["train.total_episodes=-3"], "train.total_episodes=-3; it must be a positive integer (or null: no episode budget)"),
        (["train.total_episodes=2.5"], "train.total_episodes='2.5': Value '2.5' of type 'float' could not be converted to Integer"),
        (["train.total_episodes=x"], "train.total_episodes='x': Value 'x' of type 'str' could not be converted to Integer"),
        (["experiment=platform", "buffer.prioritized=true"],
         "buffer.prioritized=true needs ViZDoom's frames; env.id='dacan_jax/Platform-v0' gives state vectors"),
    ],
)
def test_bad_input_is_one_line_and_non_zero(tmp_path, args, message):
    result = run_train(*args, f"hydra.run.dir={tmp_path / 'run'}", timeout=120)
    assert result.returncode == 2
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert lines == [f"error: {message}"] or (len(lines) == 1 and message in lines[0]), result.stderr[-1500:]
    assert not (tmp_path / "run").exists()  # refused before the run's directory is made


def test_an_episode_budget_stops_at_its_nth_episode_with_a_checkpoint_and_a_resume_goes_on(tmp_path):
    """``train.total_episodes``: Deadly Corridor's untrained episodes last tens of steps, so 3 end long
    before the step budget; resumed with a budget of 5, the run goes on counting from its 3 episodes. The
    episode rows say where each ended (``position_x``)."""
    run_dir = tmp_path / "run"
    result = run_train("experiment=deadly_corridor", "train.total_episodes=3", "train.total_steps=5000", *TINY,
                       f"hydra.run.dir={run_dir}")
    assert result.returncode == 0, result.stderr[-2000:]
    episodes = [r for r in read_rows(run_dir) if r["kind"] == "episode"]
    assert [int(r["episode"]) for r in episodes] == [1, 2, 3]
    step = int(episodes[-1]["step"])  # it stopped on the step that ended the third episode
    assert checkpoint_steps(run_dir) == [step] and step < 5000
    meta = json.loads((run_dir / "checkpoints" / str(step) / "meta" / "metadata").read_text())
    assert meta["episodes"] == 3 and meta["env_step"] == step
    assert f"done: {step} steps, 3 episodes" in result.stdout
    for r in episodes:  # where the episode ended: Deadly Corridor pays the distance along x, -100 at death
        dead = float(r["health"]) <= 0
        assert float(r["return"]) == pytest.approx(float(r["position_x"]) - 100 * dead, abs=0.01), r
    provenance = json.loads((run_dir / "provenance.json").read_text())
    assert len(provenance) == 1 and provenance[0]["seeding"] == 2 and provenance[0]["from_step"] == 0
    assert provenance[0]["machine"]["cores"] >= 1 and provenance[0]["machine"]["platform"] == "cpu"
    assert provenance[0]["machine"]["cpu"] and provenance[0]["machine"]["jax"]

    result = run_train(f"resume={run_dir}", "train.total_episodes=5")
    assert result.returncode == 0, result.stderr[-2000:]
    episodes = [r for r in read_rows(run_dir) if r["kind"] == "episode"]
    assert [int(r["episode"]) for r in episodes] == [1, 2, 3, 4, 5]
    assert int(episodes[3]["step"]) > step and checkpoint_steps(run_dir)[-1] == int(episodes[-1]["step"])
    assert f"resuming {run_dir} from checkpoint step {step}" in result.stdout
    assert [p["from_step"] for p in json.loads((run_dir / "provenance.json").read_text())] == [0, step]


@pytest.mark.parametrize("agent", ["dacan", "hybrid_sac", "nnc"])
def test_every_agent_with_n_continuous_actions_trains_with_turn_walk_and_strafe_and_resumes(tmp_path, agent):
    """n = 3 (experiment=deadly_corridor_continuous) through the CLI on the real engine: shapes, a
    checkpoint, a resume, and evaluate reading the checkpoint; with ``train.overlap=true``, as the
    baselines' test below (these are Hybrid SAC's and NNC's runs on Deadly Corridor)."""
    run_dir = tmp_path / "run"
    result = run_train("experiment=deadly_corridor_continuous", f"agent={agent}", "train.total_steps=200",
                       "checkpoint.every_steps=100", "train.overlap=true", *TINY, f"hydra.run.dir={run_dir}")
    assert result.returncode == 0, result.stderr[-2000:]
    assert result.stdout.splitlines()[0].startswith(f"training {agent} on deadly_corridor")
    assert checkpoint_steps(run_dir) == [100, 200]
    result = run_train(f"resume={run_dir}", "train.total_steps=300")
    assert result.returncode == 0, result.stderr[-2000:]
    assert "resuming" in result.stdout and checkpoint_steps(run_dir)[-1] == 300
    evaluate_one_episode(run_dir, 300)


def test_corrupted_checkpoint_is_a_clear_error(tmp_path):
    run_dir = tmp_path / "run"
    assert run_train("train.total_steps=100", "checkpoint.every_steps=100", *TINY, f"hydra.run.dir={run_dir}").returncode == 0
    for path in (run_dir / "checkpoints" / "100" / "state").rglob("*"):
        if path.is_file():
            path.write_bytes(b"garbage")
    result = run_train(f"resume={run_dir}", "train.total_steps=200")
    assert result.returncode == 2
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith(f"error: cannot restore any checkpoint in {run_dir / 'checkpoints'} (100: ")
    assert "Traceback" not in result.stderr


@pytest.mark.parametrize("agent, experiment", [("ddqn", "defend_the_center"), ("ddpg", "deadly_corridor"),
                                               ("maddpg", "defend_the_center"), ("hybrid_sac", "defend_the_center")])
def test_every_baseline_trains_through_the_cli_and_evaluate_reads_its_checkpoint(tmp_path, agent, experiment):
    """With ``train.overlap=true``: the learner's acting copy works for every agent's state. NNC's and Hybrid
    SAC's Deadly Corridor runs are the n = 3 test's above (DACAN's, the tests' default agent, are everywhere)."""
    run_dir = tmp_path / "run"
    result = run_train(f"agent={agent}", f"experiment={experiment}", "train.total_steps=200", "checkpoint.every_steps=200",
                       "train.overlap=true", *TINY, f"hydra.run.dir={run_dir}")
    assert result.returncode == 0, result.stderr[-2000:]
    assert result.stdout.splitlines()[0].startswith(f"training {agent} on {experiment}")
    assert checkpoint_steps(run_dir) == [200]
    assert any(r["kind"] == "train" and r["critic_loss"] for r in read_rows(run_dir))
    evaluation = evaluate_one_episode(run_dir, 200)
    assert evaluation.stdout.splitlines()[0].startswith(f"evaluating {agent} on {experiment}")


def test_several_engines_store_every_step_with_episode_boundaries_intact(tmp_path):
    """env.num_envs=3: one transition per agent step in the per-engine buffers, and every finished
    episode's transitions contiguous in its engine's buffer with the length the CSV logged."""
    import jax

    from dacan_jax.agents import DacanConfig, make
    from dacan_jax.checkpointing import Checkpointer
    from dacan_jax.envs import DoomEnvConfig, doom_spec
    from dacan_jax.replay import ReplayPool

    run_dir = tmp_path / "run"
    result = run_train("env.num_envs=3", "train.total_steps=450", "checkpoint.every_steps=450", "buffer.capacity=3000",
                       "train.learning_starts=64", "train.log_every_updates=10", "train.batch_size=16",
                       f"hydra.run.dir={run_dir}")
    assert result.returncode == 0, result.stderr[-2000:]
    assert "done: 450 steps" in result.stdout
    agent = make("dacan", doom_spec(DoomEnvConfig(scenario="defend_the_center")), DacanConfig())
    pool = ReplayPool(3, 3000, (80, 80), 4, 1)
    _, meta = Checkpointer(run_dir / "checkpoints", 2, True).restore(agent.init(jax.random.key(0)), pool)
    assert meta["env_step"] == 450 and pool.transitions_added == 450
    assert all(b.transitions_added > 100 for b in pool.buffers)  # every engine stepped
    stored_lengths = []
    for b, counters in zip(pool.buffers, meta["buffer_counters"]["per_env"]):
        ends = np.flatnonzero(~b.has_transition[: b.total])  # an episode's final-frame slot
        if counters["in_episode"]:
            ends = ends[ends != b.total - 1]  # the episode running at the save, cut on restore
        starts = np.r_[0, ends[:-1] + 1]
        stored_lengths += (ends - starts).tolist()
        for start, end in zip(starts, ends):
            assert (b.episode_start[start:end + 1] == start).all()  # one episode, contiguous
    logged = sorted(int(r["length"]) for r in read_rows(run_dir) if r["kind"] == "episode")
    assert logged and sorted(stored_lengths) == logged


def test_learning_options_and_diagnostics_in_metrics_csv(tmp_path):
    """n-step returns, DrQ-v2's critic trunk with twin heads, augmentation, decaying noise, prioritized replay,
    the HUD and a reward scale, a kill reward and a damage penalty through the CLI; the diagnostics columns hold numbers of the right range, and
    the returns stay the scenario's, raw and unshaped (Defend The Center: +1 a kill, -1 at death)."""
    run_dir = tmp_path / "run"
    result = run_train("experiment=defend_the_center", "train.total_steps=400", "checkpoint.every_steps=400", *TINY,
                       "agent.n_step=3", "agent.critic_trunk=16", "agent.actor_to_critic=64", "agent.critic_heads=2",
                       "agent.augmentation=shift", "agent.noise_decay_updates=100", "env.render_hud=true",
                       "env.reward_scale=0.01", "env.kill_reward=5", "env.damage_penalty=0.5",
                       "env.skill_curriculum=[1,2]", "env.skill_stage_steps=100", "buffer.prioritized=true",
                       f"hydra.run.dir={run_dir}")
    assert result.returncode == 0, result.stderr[-2000:]
    rows = read_rows(run_dir)
    episodes = [r for r in rows if r["kind"] == "episode"]
    train_rows = [r for r in rows if r["kind"] == "train"]
    assert episodes and train_rows
    for r in episodes:
        start = int(r["step"]) - int(r["length"])  # each episode plays its starting stage's skill, then the scenario's 3
        assert int(r["doom_skill"]) == (1 if start < 100 else 2 if start < 200 else 3)
        # the scenario's 26 bullets; Doom's easiest skill gives more
        assert 0 <= float(r["ammo"]) <= (26 if int(r["doom_skill"]) > 1 else 60) and float(r["health"]) <= 100
        if float(r["health"]) <= 0:  # died: the raw return is kills - 1, not a hundredth of it
            assert float(r["return"]) == float(r["kills"]) - 1
    for r in train_rows:
        assert np.isfinite(float(r["td_target_mean"]))
        assert 0 <= float(r["continuous_abs_mean"]) <= 1 and 0 <= float(r["continuous_saturated_frac"]) <= 1
    late = [r for r in train_rows if r["q_overestimation"]]
    assert late, "no train row after the first completed episode computed q_overestimation"
    assert all(np.isfinite(float(r["q_overestimation"])) and float(r["observed_return_mean"]) != 0 for r in late)
    config = (run_dir / ".hydra" / "config.yaml").read_text()
    assert "n_step: 3" in config and "render_hud: true" in config and "reward_scale: 0.01" in config
    assert "kill_reward: 5.0" in config and "damage_penalty: 0.5" in config
    assert "skill_curriculum:\n  - 1\n  - 2" in config and "skill_stage_steps: 100" in config
    assert "prioritized: true" in config


@pytest.mark.parametrize("args, message", [
    (["agent.n_step=0"], "n_step=0"),
    (["agent.critic_heads=3"], "critic_heads=3"),
    (["agent.augmentation=flip"], "augmentation='flip'"),
    (["env.reward_scale=0"], "env.reward_scale=0"),
    (["env.kill_reward=-1"], "env.kill_reward=-1.0; it must be a finite number >= 0"),
    (["env.kill_reward=nan"], "env.kill_reward=nan"),
    (["env.damage_penalty=-0.5"], "env.damage_penalty=-0.5; it must be a finite number >= 0"),
    (["env.doom_skill=0"], "doom_skill=0; valid: 1, 2, 3, 4, 5"),
    (["env.skill_curriculum=[1,6]", "env.skill_stage_steps=10"], "env.skill_curriculum=[1, 6]: skill=6; valid: 1, 2"),
    (["env.skill_curriculum=[1,3]"], "env.skill_stage_steps=0; with env.skill_curriculum=[1, 3] it must be a positive"),
    (["buffer.prioritized=true", "agent=ddqn"], "buffer.prioritized=true needs an agent whose update returns its TD "
                                               "errors; agent=ddqn does not (valid: dacan)"),
    (["buffer.prioritized=true", "buffer.priority_beta=2"], "buffer.priority_beta=2.0; it must lie in [0, 1]"),
    (["buffer.prioritized=true", "env.num_envs=2"], "buffer.prioritized=true needs one engine; got env.num_envs=2"),
])
def test_bad_learning_options_are_one_line(tmp_path, args, message):
    """In Hydra's own timestamped directory (none given): a refused run leaves no directory behind."""
    result = subprocess.run([sys.executable, "-m", "dacan_jax.train", "experiment=defend_the_center", *args],
                            capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert result.returncode == 2 and message in result.stderr and len(result.stderr.strip().splitlines()) == 1
    assert list(tmp_path.iterdir()) == []


def test_an_offline_wandb_run_writes_its_files_and_resuming_reuses_its_id(tmp_path, monkeypatch):
    monkeypatch.setenv("WANDB_MODE", "offline")
    monkeypatch.setenv("WANDB_SILENT", "true")
    run_dir = tmp_path / "run"
    first = run_train("logger=wandb", "wandb.project=tests", "train.total_steps=150", "checkpoint.every_steps=150", *TINY,
                      f"hydra.run.dir={run_dir}")
    assert first.returncode == 0, first.stderr[-2000:]
    run_id = (run_dir / "wandb_run_id").read_text().strip()
    runs = sorted((run_dir / "wandb").glob("offline-run-*"))
    assert len(runs) == 1 and runs[0].name.endswith(f"-{run_id}")
    assert (runs[0] / f"run-{run_id}.wandb").stat().st_size > 0  # the logged rows, to sync later
    second = run_train(f"resume={run_dir}", "train.total_steps=250")
    assert second.returncode == 0, second.stderr[-2000:]
    assert (run_dir / "wandb_run_id").read_text().strip() == run_id
    runs = sorted((run_dir / "wandb").glob("offline-run-*"))
    assert len(runs) == 2 and all(r.name.endswith(f"-{run_id}") for r in runs)  # the same W&B run, continued


@pytest.mark.parametrize("policy, min_kills", [("deadly_corridor", 1), ("defend_the_center", 5)])
def test_the_committed_policies_play_with_no_training(tmp_path, policy, min_kills):
    """``experiments/policies/<policy>.npz``: DACAN's default at 200,000 steps on Deadly Corridor and figure 4's
    best run, played by name, as a fresh clone would; an untrained policy kills about one monster on Defend The Center."""
    result = subprocess.run([sys.executable, "-m", "dacan_jax.evaluate", f"policy={policy}", "episodes=1",
                             f"out={tmp_path}"], capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-2000:]
    assert result.stdout.startswith(f"evaluating dacan on {policy} from ")
    assert f"experiments/policies/{policy}.npz at step " in result.stdout.splitlines()[0]
    summary = json.loads((tmp_path / "evaluation.json").read_text())
    assert summary["policy"] == f"{policy}.npz" and summary["episodes"] == 1
    assert summary["kills"]["mean"] >= min_kills  # a trained policy: it shoots
