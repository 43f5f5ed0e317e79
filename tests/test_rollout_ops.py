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
