"""Training (paper Algorithm 1): the actor-critic, rollout storage, PPO, the R2H / H2R mappers and r_cpd, CUDA-graph
replay of the update steps, the runner's loop, logs, checkpoints and the trained policy on its task.
"""
