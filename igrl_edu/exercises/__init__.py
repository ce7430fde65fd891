"""Exercises in the style of Spinning Up and CS285: check your function, then train with it.

Three halves:

- checkers, one module per exercise, on the engine in ``engine``:

  ======================  ============================  ==============================================
  module                  checker                       the student writes
  ======================  ============================  ==============================================
  ``returns``             ``check_discounted_returns``  the reward-to-go of Algorithm 2
  ``advantages``          ``check_gae``                 GAE, eq. (4) when lambda = 1
  ``surrogate``           ``check_clipped_surrogate``   the clipped objective, eq. (5)
  ``update``              ``check_ppo_update``          PPO's whole update (minibatch loop, losses, clip)
  ``bonus``               ``check_imitation_bonus``     the eq. (6) bonus from two log-probabilities
  ``reward_hook``         ``check_imitation_hook``      the reward hook that turns PPO into IBRL
  ``dagger_loop``         ``check_dagger_loop``         DAgger's loop from the library's pieces
  ``experiment``          ``check_target``              an experiment that must reach a target
  ``algorithm2``          ``check_policy_gradient``     Algorithm 2 with a baseline, end to end, on the lane task
  ======================  ============================  ==============================================

  Each calls the student's function on hand-made and random cases, compares it with the
  library's reference and either prints ``✓ ... passed N cases`` or raises an ``ExerciseError``
  naming the failing case, its inputs, expected and received answers and a HINT that
  recognises common mistakes. A function that is, holds, calls or runs a copy of the
  reference (or of the library functions that compute the same answer, or of the checkers'
  own code) is refused with a ``ReferenceUsedError`` (``reference``: found before the check,
  and stopped by a trace function that sees every frame while it runs); the library in memory
  is checked against its files first (``integrity``), and ``grading`` grades a notebook.
- ``plug``: ``train_*`` helpers run the library's real trainer with the student's function
  passed in as an argument (the trainers take it), on a tiny Fake CARLA task that trains in
  seconds; the same refusal applies there.
- ``experiment``: the protocol of homework 6 (``target_preset``, ``control_preset``, ``LANE_TARGET``,
  ``DEV_SEEDS``).

Typical use in a homework notebook::

    from igrl_edu import exercises

    def clipped_surrogate(ratio, adv, clip_eps):
        ...

    exercises.check_clipped_surrogate(clipped_surrogate)        # ✓ ... passed 14 cases
    result = exercises.train_with_student_surrogate(clipped_surrogate)
    result.column("reward_per_step")

The homework notebooks are in ``notebooks/homework``; their solutions and grading notes are for
instructors, in ``instructors/`` (``instructors/solutions``), outside the folder students open.
"""
from igrl_edu.exercises.advantages import check_gae
from igrl_edu.exercises.algorithm2 import LANE_PG, PG_TARGET, PGTarget, check_policy_gradient, lane_pg_task
from igrl_edu.exercises.bonus import check_imitation_bonus
from igrl_edu.exercises.dagger_loop import check_dagger_loop, geometric_beta, indicator_beta
from igrl_edu.exercises.engine import Case, ExerciseError, Mistake, ReferenceUsedError, run_cases
from igrl_edu.exercises.experiment import DEV_SEEDS, LANE_TARGET, Target, check_target, control_preset, target_preset
from igrl_edu.exercises.returns import check_discounted_returns
from igrl_edu.exercises.reward_hook import check_imitation_hook
from igrl_edu.exercises.surrogate import check_clipped_surrogate
from igrl_edu.exercises.update import check_ppo_update
from igrl_edu.exercises.plug import (
    TINY_ENV_KWARGS,
    TINY_NETWORK,
    guarded,
    guarded_update,
    tiny_ibrl_config,
    tiny_il_policy,
    tiny_pg_config,
    tiny_ppo_config,
    train_ibrl_with_student_bonus,
    train_ibrl_with_student_hook,
    train_pg_with_student_returns,
    train_with_student_gae,
    train_with_student_surrogate,
    train_with_student_update,
)
from igrl_edu.exercises.integrity import LibraryChangedError, library_changes, take_snapshot

take_snapshot()  # the library as imported: what every check compares the library in memory with

__all__ = [
    "Case",
    "DEV_SEEDS",
    "LANE_PG",
    "LANE_TARGET",
    "PGTarget",
    "PG_TARGET",
    "LibraryChangedError",
    "Target",
    "ExerciseError",
    "Mistake",
    "ReferenceUsedError",
    "TINY_ENV_KWARGS",
    "TINY_NETWORK",
    "check_clipped_surrogate",
    "check_dagger_loop",
    "check_discounted_returns",
    "check_gae",
    "check_imitation_bonus",
    "check_imitation_hook",
    "check_policy_gradient",
    "check_ppo_update",
    "check_target",
    "control_preset",
    "geometric_beta",
    "guarded",
    "guarded_update",
    "indicator_beta",
    "lane_pg_task",
    "library_changes",
    "run_cases",
    "target_preset",
    "tiny_ibrl_config",
    "tiny_il_policy",
    "tiny_pg_config",
    "tiny_ppo_config",
    "train_ibrl_with_student_bonus",
    "train_ibrl_with_student_hook",
    "train_pg_with_student_returns",
    "train_with_student_gae",
    "train_with_student_surrogate",
    "train_with_student_update",
]
