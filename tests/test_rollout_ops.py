"""benchmarks/rollout_ops.py on the CPU: it counts the torch ops of one rollout per policy step."""

import re

from benchmarks import rollout_ops


def test_counts_one_linear_op_per_layer_of_the_actor_and_the_critic_each_step(capsys):
    assert rollout_ops.main(["--num-envs", "2", "--hidden", "32,32"]) == 0
    out = capsys.readouterr().out
    total = float(re.search(r"([\d.]+) top-level torch ops per policy step", out).group(1))
    counts = {line.split()[1]: float(line.split()[0]) for line in out.splitlines()[1:] if line.strip()}
    # each step the policy acts (actor: 2 hidden layers + output) and the critic values the state (the same): 6
    assert counts["aten::linear"] == 6.0
    assert total + 0.05 >= sum(counts.values()) > 0  # the listed ops are some of all


def test_device_time_is_split_into_warps_kernels_and_torchs_by_name():
    kernels = [("integrate_bodies_a1b2c3_cuda_kernel_forward", 40.0), ("ampere_sgemm_128x64_tn", 12.5),
               ("eval_rewards_d4e5_cuda_kernel_forward", 10.0), ("ampere_sgemm_128x64_tn", 7.5),
               ("void at::native::vectorized_elementwise_kernel<4, ...>", 3.0)]
    warp, torch_us, by_name = rollout_ops.split_device_time(kernels)
    assert warp == 50.0 and torch_us == 23.0
    assert by_name == {"ampere_sgemm_128x64_tn": 20.0, "void at::native::vectorized_elementwise_kernel<4, ...>": 3.0}


def test_the_kernel_summary_weighs_the_rollouts_extra_time_by_torch_kernel_and_by_env():
    kernels = [("integrate_bodies_a1b2c3_cuda_kernel_forward", 40.0), ("ampere_sgemm_128x64_tn", 12.5),
               ("ampere_sgemm_128x64_tn", 7.5), ("void at::native::vectorized_elementwise_kernel<4, ...>", 4.0)]
    text = rollout_ops.kernel_summary(kernels, t_rollout_ms=1.3, t_env_ms=1.0, steps=2, top=1, num_envs=4)
    lines = text.splitlines()
    assert "Warp 0.0 ms, torch 0.0 ms (4 kernels)" in lines[0]
    # 0.3 ms above the env steps over 3 torch kernels: 100 µs each, against 8 µs of work each
    # and over 4 envs: 75 µs each
    assert ("per torch kernel: 100.0 µs (3 torch kernels per rollout, 1.5 per step; 8.0 µs of work each); "
            "per env: 75.00 µs") in lines[1]
    assert len(lines) == 3 and lines[2].endswith("ampere_sgemm_128x64_tn") and "0.02 ms" in lines[2]


def test_ops_by_line_names_the_line_of_the_package_that_launched_them():
    import torch

    from crossloco.learn.networks import EmpiricalNormalization

    norm, x = EmpiricalNormalization(3), torch.ones(4, 3)
    counts = rollout_ops.ops_by_line(lambda: norm.update(x))
    where = {w.split(":")[0] for w, _ in counts}
    assert where == {"learn/networks.py"}  # every op of the update is that module's
    names = {op for _, ops in counts for op in ops.split(",")}
    assert {"var_mean", "lerp_", "sqrt"} <= names and not names & rollout_ops.VIEW_OPS
    assert sum(counts.values()) >= 7  # the moments, the count, the rate, the delta, the two merges, the sqrt


def test_env_step_times_steps_from_a_reset_with_zero_actions_then_with_the_rollouts_own():
    import torch

    class Env:
        def __init__(self):
            self.calls = []

        def reset(self):
            self.calls.append("reset")

        def step(self, actions):
            self.calls.append(actions.clone())

    task = type("Task", (), {"env": Env()})()
    rollout_actions = torch.arange(3 * 2 * 4, dtype=torch.float32).view(3, 2, 4)  # (T, N, A)
    timed = []

    def best(fn):  # one call, and the number of env steps it made as its "time"
        before = len(task.env.calls)
        fn()
        timed.append(len(task.env.calls) - before)
        return float(len(timed))

    assert rollout_ops.env_step_times(task, rollout_actions, best) == (1.0, 2.0)
    calls = task.env.calls
    assert timed == [3, 3] and calls[0] == "reset" and calls[4] == "reset" and len(calls) == 8
    assert all(torch.equal(a, torch.zeros(2, 4)) for a in calls[1:4])
    assert all(torch.equal(a, rollout_actions[t]) for t, a in enumerate(calls[5:8]))
