"""What an asymmetric critic reads beyond the policy's input: the state the robot cannot sense.

With ``network.privileged_critic`` the critic's input is ``[s_r (true) | x_h | e_root | privileged (12)]`` (with
``env.s_r_history`` the actor's history before ``privileged``, as the actor read it): the true s_r where the actor
reads a noisy one (observation noise), and per env (crossloco/sim/randomization.py)::

    [0] ground friction | [1:5] kp, kd, effort-limit factors and joint damping, mean over the joints
    [5] action latency [s] | [6] trunk mass change [kg] | [7:10] trunk centre-of-mass shift [m]
    [10:12] this step's push (planar base velocity kick) [m/s]

Without domain randomisation these are the nominal values (friction 1, factors 1, the rest 0). The actor never
reads them, so a deployed policy needs none; only training uses the critic (legged_gym's and rsl_rl's asymmetric
actor-critic).
"""

from __future__ import annotations

import torch

__all__ = ["PRIVILEGED", "PRIVILEGED_DIM", "nominal_state", "privileged_state", "critic_input"]

PRIVILEGED = {"friction": slice(0, 1), "gains": slice(1, 5), "latency_s": slice(5, 6), "mass_delta_kg": slice(6, 7),
              "com_delta_m": slice(7, 10), "push_mps": slice(10, 12)}
PRIVILEGED_DIM = 12
_NOMINAL = (1.0, 1.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


def nominal_state(num_envs: int, device) -> torch.Tensor:
    """(N, 12) the privileged values of an env without randomisation, as one read-only expanded row: built once by
    its caller, so that a step copies nothing from the host."""
    return torch.tensor(_NOMINAL, device=device).expand(num_envs, PRIVILEGED_DIM)


def privileged_state(env) -> torch.Tensor:
    """(N, 12) the privileged values of every env of ``env`` (a :class:`crossloco.sim.env.QuadrupedEnv` with domain
    randomisation), a new tensor of device ops only."""
    dr = env.randomization
    return torch.cat([dr.friction[:, None], dr.gains.mean(dim=1), dr.latency[:, None].float() * env.cfg.sim_dt,
                      dr.mass_delta[:, None], dr.com_delta, dr.kick], dim=1)


def critic_input(obs: torch.Tensor, s_r: torch.Tensor, privileged: torch.Tensor) -> torch.Tensor:
    """``[s_r | obs without its s_r | privileged]``: the policy input ``obs`` (N, D) with its first ``s_r.shape[1]``
    columns replaced by the true ``s_r`` and ``privileged`` (N, 12) appended."""
    return torch.cat([s_r, obs[:, s_r.shape[1]:], privileged], dim=1)
