"""Starting a policy from a known controller: behaviour cloning of Raibert's equations.

The paper starts its search from a network pretrained to imitate the autonomous Raibert
equations (§5.1).  The same idea for a deep-RL policy: simulate the sampled-data Raibert
controller (held for one control step, as the policy's actions are) from drops of the paper's
distribution, record the observations it sees at every control instant and the actions it
takes, and fit the policy's mean action to them by least squares.  Alternatively the actor is
copied from an MLP weight file of the same widths (e.g. a policy trained under another reward).

Demonstrations are drawn with their own generator, never from the evaluation set (metric.md
§1).  Nothing here prints or writes.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from hopper.controllers import MlpController, RaibertController, controls
from hopper.controllers.ranges import controls_to_actions
from hopper.initial_conditions import sample_starts
from hopper.integrate import horizon_steps, simulate
from hopper.params import ModelParams

__all__ = ["copy_actor", "fit_actor", "raibert_demonstrations"]


def raibert_demonstrations(
    n_starts: int,
    rng: np.random.Generator,
    *,
    model: ModelParams,
    control_dt: float,
    sim_dt: float,
    horizon: float,
    u_ranges: tuple[tuple[float, float], tuple[float, float]],
) -> tuple[np.ndarray, np.ndarray]:
    """States and actions of the held Raibert controller at its control instants.

    Parameters
    ----------
    n_starts : drops from the paper's distribution (§5.3), drawn with ``rng``.
    model : the plant.
    control_dt : control step [s]: Raibert's controls are held this long, as a policy's are.
    sim_dt : RK4 step [s]; ``horizon`` [s]: length of each demonstration (to its fall).
    u_ranges : ``(u0_range, u1_range)`` of the actions (model.md §6): controls map linearly
        onto ``[-1, 1]`` and are clipped there.

    Returns
    -------
    ``(states (K, 12), actions (K, 2))``: every control instant before each fall.
    """
    _, _, X0 = sample_starts(n_starts, rng, model)
    raibert = RaibertController(control_period=control_dt)
    every = horizon_steps(control_dt, sim_dt)
    res = simulate(
        X0, raibert, model=model, dt=sim_dt, horizon=horizon, record_every=every, threads=1
    )
    assert res.trajectory is not None and res.times is not None
    # Samples strictly before each run's end (NaN after it; the fall itself is excluded).
    alive = res.times[None, :] < np.where(res.fell, res.t_fall, np.inf)[:, None]
    alive &= np.all(np.isfinite(res.trajectory), axis=2)
    states = res.trajectory[alive]
    u = controls(raibert, states, model.to_array())
    actions = np.clip(controls_to_actions(u, *u_ranges), -1.0, 1.0)
    return states, actions


def _actor_linears(policy: Any) -> list[Any]:
    import torch

    layers = [m for m in policy.mlp_extractor.policy_net if isinstance(m, torch.nn.Linear)]
    return [*layers, policy.action_net]


def copy_actor(policy: Any, controller: MlpController) -> None:
    """Set an SB3 policy's actor (hidden layers and action head) to an MLP controller's weights.

    The widths must match (``ValueError`` otherwise); the controller's input scaling must be
    the one the policy is trained with (the caller's responsibility: both use model.md §6).
    """
    import torch

    if not isinstance(controller, MlpController):
        raise ValueError(
            f"{controller.name!r} is not an MLP controller; its actor cannot be copied"
        )
    if controller.spec.gated:
        raise ValueError(
            f"{controller.name!r} is a gated pair of MLPs ({controller.spec.architecture}); one "
            "actor cannot hold both: start from a file of one network or from a policy .zip"
        )
    layers = controller.spec.unflatten(controller.weights[0])
    linears = _actor_linears(policy)
    shapes = [tuple(W.shape) for W, _ in layers]
    if shapes != [tuple(lin.weight.shape) for lin in linears]:
        raise ValueError(
            f"the weight file's layers {shapes} do not match the policy's "
            f"{[tuple(lin.weight.shape) for lin in linears]}"
        )
    with torch.no_grad():
        for (W, b), lin in zip(layers, linears, strict=True):
            lin.weight.copy_(torch.as_tensor(W, dtype=lin.weight.dtype))
            lin.bias.copy_(torch.as_tensor(b, dtype=lin.bias.dtype))


def fit_actor(
    policy: Any,
    observations: np.ndarray,
    actions: np.ndarray,
    *,
    epochs: int,
    batch_size: int,
    learning_rate: float,
    rng: np.random.Generator,
) -> float:
    """Fit the policy's mean action to ``actions`` (K, 2) on ``observations`` (K, 9), scaled.

    Adam on the mean squared error of the actor only (the critic and the action noise are left
    alone); minibatches in an order drawn from ``rng``.  Returns the final RMSE over all samples.
    """
    import torch

    obs = torch.as_tensor(observations, dtype=torch.float32)
    target = torch.as_tensor(actions, dtype=torch.float32)
    params = [p for lin in _actor_linears(policy) for p in lin.parameters()]
    opt = torch.optim.Adam(params, lr=learning_rate)

    def mean_action(o: Any) -> Any:
        features = policy.extract_features(o, policy.pi_features_extractor)
        return policy.action_net(policy.mlp_extractor.forward_actor(features))

    n = obs.shape[0]
    for _ in range(epochs):
        order = torch.as_tensor(rng.permutation(n))
        for lo in range(0, n, batch_size):
            idx = order[lo : lo + batch_size]
            loss = torch.mean((mean_action(obs[idx]) - target[idx]) ** 2)
            opt.zero_grad()
            loss.backward()
            opt.step()
    with torch.no_grad():
        return float(torch.sqrt(torch.mean((mean_action(obs) - target) ** 2)))
