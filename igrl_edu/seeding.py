"""Every random stream of a run, derived from its one seed.

A run has one seed, the ``seed`` field of its config (``PPOConfig.seed``, ``DAggerConfig.seed``,
...) or the seed an experiment runs a method with. Every random number the run draws comes from
a stream derived from that seed here, with ``numpy.random.SeedSequence``: the stream's name and
index are the ``spawn_key`` of a SeedSequence whose entropy is the seed, so that

- two seeds share no stream (seed 0's second demonstration episode is not seed 1's first, as it
  would be with "episode i gets seed + i"; seed 0's env 1 does not start as seed 1's env 0);
- two streams of one seed are independent (the exploration noise is not the reset noise);
- the same seed gives the same streams on every machine.

========================  ====================================================================
stream                    what it draws
========================  ====================================================================
``"torch"``               torch's global generator: the networks' initial weights, then the
                          actions sampled from pi_theta while collecting (exploration)
``"minibatches"``         the shuffling of PPO's and cloning's minibatches (and cloning's
                          validation split)
``"numpy"``               NumPy's and Python's global generators (not used by the package's
                          own code; seeded so that a user's code in a run is repeatable)
``"env_resets"``          the reset seed of each training env (its spawn points, initial
                          speeds, Fake CARLA's images; episodes after the first continue the
                          env's own generator); DAgger: one list per round
``"demonstrations"``      the reset seed of each expert episode (spawn, initial speed)
``"expert_noise"``        the expert's own randomness (Fake CARLA's Gaussian expert samples)
``"execution_noise"``     DART noise on the expert's executed action, and DAgger's beta coin
                          (index: the DAgger round)
``"refits"``              the seed of DAgger's re-fit in each round after the first (index: the
                          round; round 0 is Algorithm 1 with the run's seed, pi_IL itself)
``"evaluation"``          the reset seed of each evaluation episode: the same for every method
                          of one seed (a paired comparison), another set for every seed
========================  ====================================================================

The seeds handed to gymnasium's ``reset`` and to torch are 63-bit integers drawn from the
stream's SeedSequence: two streams collide only with probability ~ n^2 / 2^64. A stream that
seeds a nested run (DAgger's re-fit: an ``ImitationConfig`` whose own streams are derived from
it again) is a 32-bit integer, which every config accepts.

>>> reset_seeds(0, "env_resets", 3) == reset_seeds(0, "env_resets", 3)
True
>>> set(reset_seeds(0, "env_resets", 8)) & set(reset_seeds(1, "env_resets", 8))
set()
"""
from __future__ import annotations

from typing import List

import numpy as np

#: The named streams and their spawn keys (fixed numbers: a new stream is appended, never renumbered).
STREAMS = {
    "torch": 0,
    "minibatches": 1,
    "numpy": 2,
    "env_resets": 3,
    "demonstrations": 4,
    "expert_noise": 5,
    "execution_noise": 6,
    "refits": 7,
    "evaluation": 8,
}
#: Seeds for nested runs fit every config's ``seed`` field (NumPy's legacy seeding takes 32 bits).
NESTED_SEED_BITS = 32


def sequence(seed: int, stream: str, *index: int) -> np.random.SeedSequence:
    """The SeedSequence of ``stream`` (and ``index``, e.g. a DAgger round) of the run ``seed``."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"a run's seed must be an integer >= 0; got {seed!r}")
    if stream not in STREAMS:
        raise ValueError(f"unknown random stream {stream!r}; the streams are {tuple(STREAMS)}")
    if any(isinstance(i, bool) or not isinstance(i, (int, np.integer)) or i < 0 for i in index):
        raise ValueError(f"a stream's index must be integers >= 0; got {index!r}")
    return np.random.SeedSequence(int(seed), spawn_key=(STREAMS[stream], *(int(i) for i in index)))


def reset_seeds(seed: int, stream: str, n: int, *index: int) -> List[int]:
    """``n`` seeds (63-bit integers) for gymnasium's ``reset`` or ``torch.manual_seed``, drawn from ``stream``."""
    words = sequence(seed, stream, *index).generate_state(2 * int(n), dtype=np.uint32).astype(np.uint64)
    return [int(((hi << np.uint64(32)) | lo) >> np.uint64(1)) for lo, hi in zip(words[0::2], words[1::2])]


def stream_seed(seed: int, stream: str, *index: int) -> int:
    """One 63-bit seed of ``stream``: ``reset_seeds(seed, stream, 1, *index)[0]``."""
    return reset_seeds(seed, stream, 1, *index)[0]


def nested_seed(seed: int, stream: str, *index: int) -> int:
    """A 32-bit seed from ``stream``, for a run inside this one (its config derives its own streams from it)."""
    return int(sequence(seed, stream, *index).generate_state(1, dtype=np.uint32)[0])


def generator(seed: int, stream: str, *index: int) -> np.random.Generator:
    """A NumPy generator on ``stream`` (PCG64, as ``np.random.default_rng`` makes)."""
    return np.random.Generator(np.random.PCG64(sequence(seed, stream, *index)))
