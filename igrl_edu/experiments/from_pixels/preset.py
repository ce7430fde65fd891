"""The settings of the from-pixels comparison: what every (method, seed) runs, and what it costs.

A ``PixelPreset`` holds the algorithm configs every method shares (``imitation``: Algorithm 1
for every clone and DAgger re-fit; ``dagger``; ``ppo``: the RL run of PPO, RRI and IBRL; ``rri``
and ``ibrl``, built on that same PPO run) and the task's, data's and evaluation's settings. The
configs carry seed 0 and the CPU; a run sets its own (``experiment.seeded``). The methods past
the paper (``GUIDED_METHODS``, module ``guided``) read ``guided``, ``calibration``,
``dagger_beta_decay`` and the sigma_IL sweep's ``sigma_sweep``.
"""
from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from typing import Callable, Optional

from igrl_edu.algorithms.config import NetworkConfig
from igrl_edu.algorithms.dagger import DAggerConfig
from igrl_edu.algorithms.guided_ppo import GuidedPPOConfig
from igrl_edu.algorithms.ibrl import IBRLConfig
from igrl_edu.algorithms.imitation import ImitationConfig
from igrl_edu.algorithms.ppo import PPOConfig
from igrl_edu.algorithms.rri import RRIConfig
from igrl_edu.envs import CAR_WORLD_MAX_STEPS
from igrl_edu.envs.vector_frames import VectorCameraFrames
from igrl_edu.envs.wrappers import CameraFrames
from igrl_edu.experiments.experiment import SAMPLE_SECONDS
from igrl_edu.experiments.driving import SUCCESS_COMPLETION
from igrl_edu.experiments.lane_task import ALL_SPAWNS, DemoSpec

#: The methods of every preset, in table order (the lambda sweep's ``ibrl_<lam>`` follow: ``methods``).
BASE_METHODS = ("bc", "dagger", "ppo", "rri", "rri_frozen", "ibrl")
#: The methods past the paper, after the lambda sweep (``guided``): DAgger with the geometric beta, IBRL
#: with a calibrated sigma_IL, and guided PPO (DAPG's demonstrations, Kickstarting's teacher), all from one clone.
DAGGER_GEOMETRIC, IBRL_CALIBRATED = "dagger_geometric", "ibrl_calibrated"
GUIDED_METHODS = (DAGGER_GEOMETRIC, IBRL_CALIBRATED, "guided_dapg")
#: Built, tested and run by ``run_method``, but not in the comparison (``PixelPreset.extra_methods``).
EXTRA_METHODS = ("guided_kickstart",)
#: The name prefix of the sigma_IL sweep's methods: ``ibrl_sigma0.2`` is IBRL with sigma_IL = 0.2 (a study of its own).
SIGMA_PREFIX = "ibrl_sigma"
#: The metrics of every evaluation (``driving.LaneEvaluation``'s), route completion first: the score.
METRICS = ("route_completion", "success_rate", "on_road_rate", "mean_distance", "reward_per_step", "mean_abs_offset")
#: Rough CPU seconds per env step of collection or evaluation (camera frames, the CNN's forward).
STEP_SECONDS = 4e-4


def rl_configs(ppo: PPOConfig, rri_warmup_epochs: int = 3, rri_init_log_std: float = -1.5,
               bonus_lambda: float = 0.05) -> dict:
    """The RL configs of one preset, all on the same PPO run ("held the training hyperparameters fixed", Sec. 5.1).

    ``ppo``: PPO from a random network (pi_PPO; its ``network.init_log_std``, -0.5 in every preset,
    gives sigma ~ 0.6 to explore). ``rri``: RRI from the clone (pi_RRI, Sec. 3.2): of the K epochs,
    the first ``rri_warmup_epochs`` train only the critic, and log sigma is reset from the
    clone's fitted ~0.05 to ``rri_init_log_std`` (sigma ~ 0.22) to explore. ``ibrl``: IBRL with
    lambda = ``bonus_lambda`` (pi_IBRL, eq. 6; paper: 0.05). ``guided``: guided PPO from the clone,
    its log sigma reset as RRI's, with DAPG's reference schedule lambda_k = 1 * 0.95^k (no critic
    warm-up: the guide term holds the actor near the clone while the critic learns).
    """
    return {
        "ppo": ppo,
        "rri": RRIConfig(ppo=dataclasses.replace(ppo, epochs=ppo.epochs - rri_warmup_epochs),
                         value_warmup_epochs=rri_warmup_epochs, init_log_std=rri_init_log_std),
        "ibrl": IBRLConfig(ppo=ppo, bonus_lambda=bonus_lambda),
        "guided": GuidedPPOConfig(ppo=ppo, guide_coef=1.0, guide_decay=0.95, init_log_std=rri_init_log_std),
    }


def dagger_config(imitation: ImitationConfig, rounds: int = 3, cars: int = 4,
                  steps_per_car: int = CAR_WORLD_MAX_STEPS) -> DAggerConfig:
    """DAgger's rounds: ``rounds`` after the expert's own frames (round 0 = pi_IL), each ``cars`` cars from
    random spawn points driving ``steps_per_car`` steps (one whole episode), Ross et al.'s beta = 1, 0, 0, ...;
    every re-fit is Algorithm 1 as ``imitation`` says."""
    return DAggerConfig(rounds=rounds, steps_per_round=cars * steps_per_car, num_envs=cars, beta="indicator",
                        imitation=imitation)


#: Algorithm 1 at the paper's scale: 30 passes over the data, n = 64, eta = 1e-3 (Adam), the CIL CNN.
PAPER_IMITATION = ImitationConfig(epochs=30, batch_size=64, lr=1e-3, network=NetworkConfig(arch="cil"))
#: PPO at the paper's scale (Sec. 5.2: 100 epochs, batch 1000): 8 cars in lockstep, each from a random
#: spawn point at every reset; lr annealed linearly to 0; 5 passes of minibatches of 250 (as in our
#: Fake CARLA reproduction).
PAPER_PPO = PPOConfig(epochs=100, steps_per_epoch=1000, num_envs=8, lr=1e-3, anneal_lr=True, update_epochs=5,
                      minibatch_size=250, network=NetworkConfig(arch="cil", init_log_std=-0.5))
_PAPER_RL = rl_configs(PAPER_PPO)


@dataclass(frozen=True)
class PixelPreset:
    """Everything one (method, seed) of the from-pixels comparison runs. The defaults: the paper's scale."""

    name: str  # printed in reports
    # -- the task
    image_shape: tuple = (3, 88, 200)  # (C, H, W) of one camera frame (paper: CARLA's 3 x 88 x 200)
    frames: int = 2  # camera frames stacked per observation: motion shows the speed
    # -- the expert's data, and Algorithm 1
    demos: DemoSpec = DemoSpec(2, (0,))  # pi_IL's frames: 2 clean episodes from spawn point 0 (400)
    bc_sizes: tuple = (  # the cloning curve along expert labels (200 per episode), data spread over the map
        DemoSpec(1, (0,)), DemoSpec(2, (0,)), DemoSpec(4, (0, 3, 6, 9)), DemoSpec(6, (0, 2, 4, 6, 8, 10)),
        DemoSpec(12, ALL_SPAWNS))
    imitation: ImitationConfig = PAPER_IMITATION  # every clone and every DAgger re-fit; its network is
    # every policy's and value's CNN: "cil" (ref. [4]) or "small_cnn"
    # -- the learners
    dagger: DAggerConfig = dagger_config(PAPER_IMITATION)  # DAgger (its re-fits: ``imitation``)
    ppo: PPOConfig = _PAPER_RL["ppo"]  # PPO from scratch: the RL run every RL method shares
    rri: RRIConfig = _PAPER_RL["rri"]  # RRI: that run, its critic's warm-up counted in the K epochs
    ibrl: IBRLConfig = _PAPER_RL["ibrl"]  # IBRL: that run on the eq. (6) reward
    lambda_sweep: tuple = (5e-4, 5e-6)  # further lambdas, decades below 0.05: with the clone's fitted
    # sigma (0.001 on the brake, fit_std's floor) the bonus at 0.05 is ~10^4 times the lane reward
    # -- past the paper (module guided)
    guided: GuidedPPOConfig = _PAPER_RL["guided"]  # guided PPO (guided_dapg, guided_kickstart): that run plus
    # the decaying forward-KL term, from the clone
    calibration: DemoSpec = DemoSpec(3, (3, 6, 9))  # held-out clean expert episodes from spawn points the
    # clone never saw: ibrl_calibrated's rule measures the clone's residual on them (their labels are counted)
    dagger_beta_decay: float = 0.5  # p of dagger_geometric's beta_i = p^i (Ross et al.'s second schedule)
    sigma_sweep: tuple = (0.05, 0.1, 0.15, 0.2, 0.4)  # sigma_IL of IBRL's sweep (``sigma_methods``: not the
    # comparison); 0.15 was added after the first seeds showed the change between 0.1 and 0.2
    extra_methods: tuple = EXTRA_METHODS  # methods run_method runs outside the comparison: Kickstarting's guided
    # PPO (the quick comparison's CPU budget of 10 seeds did not cover it)
    # -- evaluation
    eval_spawn_indices: tuple = ALL_SPAWNS  # evaluation episodes start at each of these spawn points ...
    eval_repeats: int = 1  # ... this many times, each start's initial speed from the seed's evaluation stream
    eval_max_steps: int = CAR_WORLD_MAX_STEPS  # horizon of an evaluation episode (steps of 0.1 s)
    eval_every: int = 10  # RL: evaluate the policy every this many epochs (and before the first update)
    threshold: float = 0.9  # mean route completion that counts as "reached" for env steps (labels) to threshold
    path_spawn: int = 6  # the spawn point whose driven paths the map shows (a straight, then the chicane)
    failure_frames: int = 4  # camera frames kept before a car leaves the road (for the report's figure)

    def __post_init__(self):
        object.__setattr__(self, "image_shape", tuple(int(d) for d in self.image_shape))
        object.__setattr__(self, "lambda_sweep", tuple(float(v) for v in self.lambda_sweep))
        object.__setattr__(self, "sigma_sweep", tuple(float(v) for v in self.sigma_sweep))
        object.__setattr__(self, "extra_methods", tuple(self.extra_methods))
        if not set(self.extra_methods) <= set(EXTRA_METHODS):
            raise ValueError(f"PixelPreset.extra_methods must be among {EXTRA_METHODS}; got {self.extra_methods}")
        if self.dagger.imitation != self.imitation:
            raise ValueError("PixelPreset.dagger.imitation must be PixelPreset.imitation (DAgger re-fits as every clone is fitted)")
        if self.ppo.network.arch != self.imitation.network.arch:
            raise ValueError(f"PixelPreset: every policy has the same CNN; got {self.ppo.network.arch!r} for PPO and "
                             f"{self.imitation.network.arch!r} for cloning")
        warmup = self.rri.value_warmup_epochs
        if warmup >= self.ppo.epochs:
            raise ValueError(f"PixelPreset.rri.value_warmup_epochs ({warmup}) must leave RRI "
                             f"some of the {self.ppo.epochs} epochs")
        if self.rri.ppo != dataclasses.replace(self.ppo, epochs=self.ppo.epochs - warmup) or self.ibrl.ppo != self.ppo:
            raise ValueError("PixelPreset: RRI and IBRL must run PPO's settings (RRI with its warm-up within the K "
                             "epochs); build them with rl_configs(ppo)")
        if self.demos not in self.bc_sizes:
            raise ValueError("PixelPreset.bc_sizes must include demos (the clone pi_IL is one point of the curve)")
        if self.ibrl.bonus_lambda in self.lambda_sweep:
            raise ValueError(f"PixelPreset.lambda_sweep repeats IBRL's bonus_lambda = {self.ibrl.bonus_lambda}")
        if not all(v > 0 for v in self.sigma_sweep):
            raise ValueError(f"PixelPreset.sigma_sweep: every sigma_IL must be > 0; got {self.sigma_sweep}")
        if self.guided.ppo != self.ppo:
            raise ValueError("PixelPreset.guided must run PPO's settings; build it with rl_configs(ppo)")
        if not 0.0 < self.dagger_beta_decay < 1.0:
            raise ValueError(f"PixelPreset.dagger_beta_decay must be in (0, 1); got {self.dagger_beta_decay}")

    @property
    def arch(self) -> str:
        """The CNN of every policy and value."""
        return self.imitation.network.arch

    @property
    def env_kwargs(self) -> dict:
        """``gym.make`` keyword arguments of one camera frame on the lane task."""
        return {"observation": "camera", "reward": "lane", "image_shape": self.image_shape}

    @property
    def wrapper(self) -> Optional[Callable]:
        """What is put around a single env the policies read (the frame stack), or None for one frame."""
        k = self.frames
        return None if k == 1 else (lambda env: CameraFrames(env, k))

    @property
    def vector_wrapper(self) -> Optional[Callable]:
        """The same around the native vector env of several cars (``VectorCameraFrames``), or None."""
        k = self.frames
        return None if k == 1 else (lambda venv: VectorCameraFrames(venv, k))

    @property
    def env_steps(self) -> int:
        """Every RL method's budget of env steps."""
        return self.ppo.epochs * self.ppo.steps_per_epoch

    @property
    def methods(self) -> tuple:
        """The comparison's methods: the paper's, IBRL at each lambda of the sweep, then those past the paper."""
        return BASE_METHODS + tuple(ibrl_method(lam) for lam in self.lambda_sweep) + GUIDED_METHODS

    @property
    def sigma_methods(self) -> tuple:
        """The sigma_IL sweep's methods, ``ibrl_sigma<s>``."""
        return tuple(sigma_method(s) for s in self.sigma_sweep)

    @property
    def study_methods(self) -> tuple:
        """What ``run_method`` runs besides the comparison (``igrl reproduce`` does not): the sweep and ``extra_methods``."""
        return self.sigma_methods + tuple(self.extra_methods)


def ibrl_method(bonus_lambda: float) -> str:
    """The method name of IBRL with another lambda: ``ibrl_0.01``."""
    return f"ibrl_{bonus_lambda:g}"


def sigma_method(sigma: float) -> str:
    """The method name of IBRL with sigma_IL fixed at ``sigma``: ``ibrl_sigma0.2``."""
    return f"{SIGMA_PREFIX}{sigma:g}"


def sigma_of(method: str) -> Optional[float]:
    """The sigma_IL of a sweep method (``ibrl_sigma0.2`` -> 0.2); None for every other method."""
    return float(method[len(SIGMA_PREFIX):]) if method.startswith(SIGMA_PREFIX) else None


def _small_cnn(config, **changes):
    return dataclasses.replace(config, network=dataclasses.replace(config.network, arch="small_cnn"), **changes)


_QUICK_IMITATION = _small_cnn(PAPER_IMITATION)
_TINY_IMITATION = _small_cnn(PAPER_IMITATION, epochs=3)

PRESETS = {
    # The paper's scale, for a GPU: CARLA's 3 x 88 x 200 frames, the CIL CNN of ref. [4],
    # 100 epochs x 1000 steps per RL method (the paper's Real CARLA run).
    "paper": PixelPreset(name="paper"),
    # A 2-core CPU: frames of 3 x 16 x 32 and the two-layer CNN; the same data, DAgger rounds,
    # PPO settings and evaluation, and half the paper's env steps per RL method (50 x 1000:
    # the budget the 15-minute target leaves for 6 RL methods x 5 seeds, docs/pixels_notes.md).
    "quick": PixelPreset(name="quick", image_shape=(3, 16, 32), imitation=_QUICK_IMITATION,
                         dagger=dagger_config(_QUICK_IMITATION), **rl_configs(_small_cnn(PAPER_PPO, epochs=50))),
    # Lesson 09 (minutes in one process): the quick preset with 20 epochs of RL.
    "lesson": PixelPreset(name="lesson", image_shape=(3, 16, 32), imitation=_QUICK_IMITATION,
                          dagger=dagger_config(_QUICK_IMITATION), **rl_configs(_small_cnn(PAPER_PPO, epochs=20)),
                          eval_every=5),
    # Seconds: tests and smoke runs only.
    "tiny": PixelPreset(
        name="tiny", image_shape=(3, 12, 24), demos=DemoSpec(1, (0,)),
        bc_sizes=(DemoSpec(1, (0,)), DemoSpec(2, (0, 6))), imitation=_TINY_IMITATION,
        dagger=dagger_config(_TINY_IMITATION, rounds=1, cars=2, steps_per_car=30),
        **rl_configs(_small_cnn(PAPER_PPO, epochs=3, steps_per_epoch=200, num_envs=4, minibatch_size=100), rri_warmup_epochs=1),
        lambda_sweep=(0.5,), calibration=DemoSpec(1, (6,)), sigma_sweep=(0.3,), eval_spawn_indices=(0, 6),
        eval_max_steps=30, eval_every=2, failure_frames=2),
}


def methods(preset: PixelPreset) -> tuple:
    """The methods of ``preset``: ``BASE_METHODS``, IBRL at each lambda of the sweep, then ``GUIDED_METHODS``."""
    return preset.methods


def estimated_seconds(method: str, preset: PixelPreset) -> float:
    """A task's rough cost (only the order matters: reproduce starts the longest first)."""
    step, sample = STEP_SECONDS, SAMPLE_SECONDS[preset.arch]
    il_epochs, dagger = preset.imitation.epochs, preset.dagger
    evaluation = len(preset.eval_spawn_indices) * preset.eval_repeats * preset.eval_max_steps * step
    clone = preset.demos.pairs * (step + il_epochs * sample)
    if method == "bc":
        return sum(s.pairs * (step + il_epochs * sample) + evaluation for s in preset.bc_sizes)
    if method in ("dagger", DAGGER_GEOMETRIC):
        per_round = dagger.steps_per_round
        data = [preset.demos.pairs + i * per_round for i in range(dagger.rounds + 1)]
        return sum(n * il_epochs * sample + per_round * step + evaluation for n in data)
    updates = preset.env_steps * preset.ppo.update_epochs * 2 * sample  # policy and value
    evaluations = (preset.ppo.epochs // preset.eval_every + 2) * evaluation
    return (0.0 if method == "ppo" else clone) + preset.env_steps * step + updates + evaluations


def preset_values(preset: PixelPreset) -> dict:
    """The preset as JSON values, as run.json, summary.json and the report name them (``DemoSpec``s
    as dicts, tuples as lists): equal to itself read back from JSON."""
    il, dagger, ppo, rri = preset.imitation, preset.dagger, preset.ppo, preset.rri
    d = {
        "name": preset.name, "image_shape": preset.image_shape, "frames": preset.frames, "arch": preset.arch,
        "demos": dataclasses.asdict(preset.demos), "bc_sizes": [dataclasses.asdict(s) for s in preset.bc_sizes],
        "il_epochs": il.epochs, "il_batch_size": il.batch_size, "il_lr": il.lr,
        "dagger_rounds": dagger.rounds, "dagger_num_envs": dagger.num_envs,
        "dagger_steps_per_car": dagger.steps_per_round // dagger.num_envs, "dagger_beta": dagger.beta,
        "epochs": ppo.epochs, "steps_per_epoch": ppo.steps_per_epoch, "num_envs": ppo.num_envs, "lr": ppo.lr,
        "update_epochs": ppo.update_epochs, "minibatch_size": ppo.minibatch_size,
        "ppo_init_log_std": ppo.network.init_log_std, "rri_init_log_std": rri.init_log_std,
        "rri_value_warmup_epochs": rri.value_warmup_epochs, "bonus_lambda": preset.ibrl.bonus_lambda,
        "lambda_sweep": preset.lambda_sweep, "guided_coef": preset.guided.guide_coef,
        "guided_decay": preset.guided.guide_decay, "guided_init_log_std": preset.guided.init_log_std,
        "calibration": dataclasses.asdict(preset.calibration), "dagger_beta_decay": preset.dagger_beta_decay,
        "sigma_sweep": preset.sigma_sweep, "eval_spawn_indices": preset.eval_spawn_indices,
        "eval_repeats": preset.eval_repeats, "eval_max_steps": preset.eval_max_steps, "eval_every": preset.eval_every,
        "success_completion": SUCCESS_COMPLETION, "threshold": preset.threshold, "path_spawn": preset.path_spawn,
        "failure_frames": preset.failure_frames, "env_steps": preset.env_steps, "methods": list(preset.methods),
    }
    return json.loads(json.dumps(d))
