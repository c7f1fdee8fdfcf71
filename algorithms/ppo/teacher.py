"""A teacher's actions on the MDP's own states: the data of a policy's pretraining.

A policy that sees a preview (``ppo-preview``) learns by PPO alone to use little of it: on
the lane changes its J stays about eight times that of ``mpc`` with the same oracle
preview, which plans over the whole horizon with a model of the platform. This module
turns any registered cueing algorithm (the *teacher*, ``mpc`` by default) into labelled
MDP data, so that the actor can start from the teacher's behaviour (behaviour cloning,
:mod:`.pretrain`) and PPO then improves it on the MDP's reward.

The teacher runs as on a board: it gets a :class:`~mcabench.types.CueingSetup` with an
``oracle`` preview of the length it declares, and each step's
:class:`~mcabench.types.CueingInput` with the true platform state. Its command
``(a, omega)`` becomes the MDP action ``[(a - a_k) / da_max, (omega - omega_k) /
domega_max]``, clipped to [-1, 1] (the MDP cannot change its command faster). Which
actions drive the platform is a separate choice: the teacher's own (the teacher's state
distribution) or a student's, with the teacher still labelling every state the student
visits (DAgger, Ross et al. 2011), since a student that only saw the teacher's states
drifts to states it never learnt.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from mcabench.platform import advance
from mcabench.types import CueingAlgorithm, CueingInput, CueingSetup, PlatformState, Workspace
from mcabench.vestibular import VestibularModel

from .config import MDPConfig
from .mdp import (
    apply_guarded_action,
    at_limit,
    episode_reference,
    make_guard,
    observation,
    reference_values,
    step_error_state,
    vestibular_model,
)

FloatArray = NDArray[np.float64]
Actor = Callable[[FloatArray], FloatArray]
"""A deterministic policy on one normalised observation, shape (obs_dim,) -> (2,)."""

TEACHER_EPISODE_TAG = 7_919
"""Mixed into every teacher episode's seed: the episodes differ from any training
environment's (seeded ``s .. s + n_envs - 1``) and from the validation ones (20,000 on)."""


@dataclass(frozen=True)
class TeacherData:
    """Labelled MDP states.

    Attributes
    ----------
    obs : ndarray, shape (n, obs_dim)
        Normalised observations, as the MDP's policy sees them.
    action : ndarray, shape (n, 2)
        The teacher's action in each state, in [-1, 1].
    clipped : float
        Share of the action entries the [-1, 1] bound changed (the teacher's command
        moved faster than the MDP allows).
    episodes : int
        Episodes run; an episode that reaches a workspace limit ends there.
    ended_at_limit : int
        Of them, those that reached a limit.
    """

    obs: FloatArray
    action: FloatArray
    clipped: float
    episodes: int
    ended_at_limit: int

    @staticmethod
    def concat(parts: list[TeacherData]) -> TeacherData:
        """All states of ``parts`` in one data set."""
        n = sum(len(p.obs) for p in parts)
        return TeacherData(
            obs=np.concatenate([p.obs for p in parts]),
            action=np.concatenate([p.action for p in parts]),
            clipped=sum(p.clipped * p.action.size for p in parts) / max(2 * n, 1),
            episodes=sum(p.episodes for p in parts),
            ended_at_limit=sum(p.ended_at_limit for p in parts),
        )


def episode_rng(seed: int, episode: int) -> np.random.Generator:
    """The generator of teacher episode ``episode`` of data seed ``seed``."""
    return np.random.default_rng([TEACHER_EPISODE_TAG, seed, episode])


def teacher_episode(
    teacher: CueingAlgorithm,
    mdp: MDPConfig,
    rng: np.random.Generator,
    *,
    student: Actor | None = None,
    seed: int = 0,
    workspace: Workspace | None = None,
) -> TeacherData:
    """One MDP episode drawn from ``rng``, labelled by ``teacher``.

    Parameters
    ----------
    teacher : CueingAlgorithm
        Any lateral cueing algorithm; it is reset here with an oracle preview of its
        ``preview_steps``.
    mdp : MDPConfig
        The MDP: episodes, action scales, observation, the guard inside it.
    rng : numpy Generator
        Draws the episode's reference (:func:`.mdp.episode_reference`).
    student : callable or None
        Drives the platform when given; None: the teacher's own actions do.
    seed : int
        The teacher's ``CueingSetup.seed``.
    workspace : Workspace or None
        The limits the teacher is told (its ``CueingSetup.workspace``); None: the
        platform's (``Workspace()``, 1.2 m).
    """
    f_v, w_v = episode_reference(rng, mdp)
    n = len(f_v)
    p = teacher.preview_steps
    f_pad = np.concatenate((f_v, np.full(p, f_v[-1])))
    w_pad = np.concatenate((w_v, np.full(p, w_v[-1])))
    setup = CueingSetup(
        dt=mdp.dt,
        workspace=workspace or Workspace(),
        vestibular=VestibularModel(mdp.vestibular, dt=mdp.dt),
        g=mdp.g,
        preview_steps=p,
        preview_mode="oracle" if p else "none",
        seed=seed,
        n_steps=n,
        axis_pair=mdp.axis_pair,
    )
    teacher.reset(setup=setup)
    guard = make_guard(mdp)
    err_ss = vestibular_model(mdp) if mdp.error_state else None
    x_err = np.zeros(mdp.n_error_state)
    obs = np.zeros((n, mdp.obs_dim))
    labels = np.zeros((n, 2))
    y = v = a = phi = w = 0.0
    steps, at_lim = n, False
    for k in range(n):
        prev = None
        if mdp.reference_offsets:
            prev = reference_values(f_v, w_v, k, mdp.reference_offsets)
        obs[k] = observation(y, v, a, phi, w, f_v[k], w_v[k], mdp, prev, x_err)
        future = np.stack((f_pad[k + 1 : k + 1 + p], w_pad[k + 1 : k + 1 + p]), axis=1)
        cmd = teacher.step(
            CueingInput(k, float(f_v[k]), float(w_v[k]), future, PlatformState(y, v, a, phi, w))
        )
        labels[k] = ((cmd.a - a) / mdp.da_max, (cmd.omega - w) / mdp.domega_max)
        action = labels[k] if student is None else student(obs[k])
        a_new, w_new = apply_guarded_action(y, v, a, w, np.clip(action, -1.0, 1.0), mdp, guard)
        a, w = float(a_new), float(w_new)
        y, v, phi = advance(y, v, phi, a, w, mdp.dt)
        if err_ss is not None:
            f_m = a + mdp.g * np.sin(phi)
            x_err = step_error_state(x_err, f_m - f_v[k], w - w_v[k], err_ss)
        if at_limit(y, phi, mdp):
            steps, at_lim = k + 1, True
            break
    raw = labels[:steps]
    action = np.clip(raw, -1.0, 1.0)
    return TeacherData(
        obs=obs[:steps],
        action=action,
        clipped=float(np.mean(action != raw)),
        episodes=1,
        ended_at_limit=int(at_lim),
    )


def teacher_data(
    make_teacher: Callable[[], CueingAlgorithm],
    mdp: MDPConfig,
    episodes: range,
    *,
    seed: int,
    student: Actor | None = None,
    workspace: Workspace | None = None,
) -> TeacherData:
    """:func:`teacher_episode` over the episodes ``episodes`` of data seed ``seed``."""
    parts = [
        teacher_episode(
            make_teacher(),
            mdp,
            episode_rng(seed, i),
            student=student,
            seed=seed,
            workspace=workspace,
        )
        for i in episodes
    ]
    return TeacherData.concat(parts)
