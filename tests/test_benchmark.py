"""The benchmark command runs and its JSON has every field, positive (no timing thresholds here)."""

import json
import subprocess
import sys


def positive_numbers(tree, path=""):
    if isinstance(tree, dict):
        for key, value in tree.items():
            yield from positive_numbers(value, f"{path}.{key}")
    elif isinstance(tree, list):
        for i, value in enumerate(tree):
            yield from positive_numbers(value, f"{path}[{i}]")
    elif isinstance(tree, (int, float)) and not isinstance(tree, bool):
        yield path, tree


def test_benchmark_smoke_writes_every_field(tmp_path):
    out = tmp_path / "bench.json"
    result = subprocess.run([sys.executable, "-m", "dacan_jax.benchmark", "--smoke", "--num-envs", "2", "--json", str(out)],
                            capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr[-2000:]
    data = json.loads(out.read_text())
    assert {r["agent"] for r in data["update_step"]} == {"dacan", "ddqn", "ddpg", "maddpg", "nnc", "hybrid_sac"}
    for row in data["update_step"]:
        assert set(row) >= {"ms_per_update", "gflop_per_update", "achieved_gflops", "fraction_of_peak",
                            "gbytes_per_update", "achieved_gbytes_per_s", "compile_s"}
    assert {r["variant"] for r in data["update_step"]} >= {"shared torso", "shared torso, XLA defaults", "XLA defaults",
                                                          "trunk 50, twin Q, no guard", "no guard"}
    assert "non-finite guard / none: dacan (trunk 50, twin Q)" in result.stdout
    assert set(data["training"]) >= {"act_env_store_ms", "sample_update_ms", "sum_of_parts_steps_per_s",
                                     "trainer_steps_per_s", "trainer_overlap_steps_per_s", "trainer_vs_parts"}
    assert set(data["num_envs"]) == {"2"}
    assert set(data["env"]) >= {"env_steps_per_s", "bare_steps_per_s", "overhead_ratio"}
    assert set(data["act_during_update"]) >= {"act_alone_ms", "act_during_update_same_device_ms",
                                              "act_during_update_acting_device_ms"}
    assert data["act_during_update"]["acting_device"] == "cpu:1"
    assert "overlap_vs_no_overlap" in data["training"]
    assert set(data["replay"]) >= {"bytes_per_transition", "rss_before_gib", "rss_after_gib", "sample_ms",
                                   "prioritized_sample_ms", "prioritized_over_uniform"}
    assert "replay sample (batch 32" in result.stdout
    assert data["matmul_peak"]["gflops"] > 0 and data["memory_bandwidth"]["gbytes_per_s"] > 0
    assert data["matmul_update_shape"]["gflops"] > 0
    assert set(data["platform"]["agents"]) == {"mpdqn", "pdqn", "dacan", "dacan_multipass", "hybrid_sac"} and "platform trainer (mpdqn" in result.stdout
    assert data["platform"]["reference_env_step_ms"] > 0 and data["platform"]["trainer_mpdqn_reference_env_steps_per_s"] > 0
    assert "the reference (hybrid-platform)" in result.stdout
    numbers = dict(positive_numbers(data))
    assert len(numbers) > 40 and all(v > 0 for v in numbers.values()), {k: v for k, v in numbers.items() if v <= 0}
    assert "of peak" in result.stdout and "XLA_CPU_OPTIONS / XLA defaults" in result.stdout and "trainer steps/s by env.num_envs" in result.stdout
