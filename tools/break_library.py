"""Do a lesson's assertions test the science? Break one piece of the library and run the lesson.

    python tools/break_library.py --list
    python tools/break_library.py notebooks/04_ppo.ipynb clip-missing gae-sign
    python tools/break_library.py notebooks/04_ppo.ipynb --file igrl_edu/algorithms/core.py \\
        --old "return torch.minimum(ratio * adv, clipped * adv)" --new "return ratio * adv"

Each mutation replaces one snippet in a scratch copy of ``igrl_edu`` (the working tree is never
touched) and executes the notebook against that copy (``PYTHONPATH`` first on the path). The
report says, per mutation, whether the lesson failed and in which cell, with the error's last
line: an assertion that names the broken piece is what we want to see. A lesson that runs to
the end with a broken library has an assertion missing.
"""
from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
from dataclasses import dataclass

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@dataclass(frozen=True)
class Mutation:
    file: str  # relative to the repository root; several files: separated by "|", one per snippet
    old: str  # the exact snippet to replace (must occur once); several: separated by "\n---\n"
    new: str  # the replacement(s), in the same order
    what: str  # the slip it imitates


#: Typical slips, one piece of the library each. Lessons list which of them their assertions catch.
MUTATIONS = {
    "eq8-no-abs": Mutation("igrl_edu/envs/rewards.py", "1.0 - abs(steer)\n---\n1.0 - absf(a[..., 0])",
                           "1.0 - steer\n---\n1.0 - a[..., 0]", "eq. (8) with the printed (1 - a0)"),
    "eq8-no-half": Mutation("igrl_edu/envs/rewards.py", "0.5 * (", "1.0 * (", "eq. (8) without its factor 1/2"),
    "returns-no-reset": Mutation("igrl_edu/algorithms/core.py", "running = rew[t] + gamma * not_done[t] * running",
                                 "running = rew[t] + gamma * running", "reward-to-go that runs across episode ends"),
    "returns-off-by-one": Mutation("igrl_edu/algorithms/core.py", "running = rew[t] + gamma * not_done[t] * running",
                                   "running = gamma * (rew[t] + not_done[t] * running)", "reward-to-go discounted one step too much"),
    "gae-sign": Mutation("igrl_edu/algorithms/core.py", "return rew + gamma * next_val * (1.0 - terminated.to(rew.dtype)) - val",
                         "return val - rew - gamma * next_val * (1.0 - terminated.to(rew.dtype))", "TD residual of the wrong sign"),
    "gae-no-lambda": Mutation("igrl_edu/algorithms/core.py", "running = delta[t] + gamma * gae_lambda * not_done[t] * running",
                              "running = delta[t] + gamma * not_done[t] * running", "GAE that ignores lambda"),
    "gae-bootstrap-at-termination": Mutation("igrl_edu/algorithms/core.py", "next_val * (1.0 - terminated.to(rew.dtype))",
                                             "next_val", "bootstrapping from V of a terminal state"),
    "clip-missing": Mutation("igrl_edu/algorithms/core.py", "return torch.minimum(ratio * adv, clipped * adv)",
                             "return ratio * adv", "PPO without the clip"),
    "clip-product": Mutation("igrl_edu/algorithms/core.py", "return torch.minimum(ratio * adv, clipped * adv)",
                             "return torch.clamp(ratio * adv, 1.0 - clip_eps, 1.0 + clip_eps)", "eq. (5) as printed: clip(R A)"),
    "pg-loss-sign": Mutation("igrl_edu/algorithms/core.py", "return -(psi.detach() * logp).mean()",
                             "return (psi.detach() * logp).mean()", "policy-gradient descent instead of ascent"),
    "bonus-sign": Mutation("igrl_edu/algorithms/ibrl.py", "return bonus_lambda * (logp_il - logp_theta)",
                           "return bonus_lambda * (logp_theta - logp_il)", "the eq. (6) bonus with the wrong sign"),
    "bonus-no-entropy": Mutation("igrl_edu/algorithms/ibrl.py", "return bonus_lambda * (logp_il - logp_theta)",
                                 "return bonus_lambda * logp_il", "the bonus without -log pi_theta"),
    "expert-unclipped": Mutation("igrl_edu/envs/experts.py", "if self.clip:", "if False:", "the Gaussian expert's samples left unclipped"),
    "std-not-fitted": Mutation("igrl_edu/algorithms/imitation.py", '        sigma = fit_std(policy, fit_obs, fit_act, floor=floor)\n',
                               '        sigma = torch.full((policy.spec["act_dim"],), 0.5)\n', "the clone's sigma not fitted"),
    "rri-no-copy": Mutation("igrl_edu/algorithms/rri.py", "        copy_weights(source, policy)  # pi_theta_0 = pi_theta_IL",
                            "        pass  # pi_theta_0 random", "RRI that does not start from the clone"),
    "mse-wrong": Mutation("igrl_edu/algorithms/imitation.py", "return ((target - pred) ** 2).mean()",
                          "return (target - pred).abs().mean()", "Algorithm 1 with an L1 loss"),
    # lessons 03 and 04
    "pg-loss-sum": Mutation("igrl_edu/algorithms/core.py", "return -(psi.detach() * logp).mean()",
                            "return -(psi.detach() * logp).sum()", "eq. (3) summed over the batch, not averaged"),
    "totals-no-restart": Mutation("igrl_edu/algorithms/core.py", "start = done[t].to(torch.bool)",
                                  "start = torch.zeros_like(start)", "episode totals that never restart at an episode end"),
    "baseline-sign": Mutation("igrl_edu/algorithms/policy_gradient.py", 'return rtg - roll.val if psi == "baseline" else rtg',
                              'return rtg + roll.val if psi == "baseline" else rtg', "the baseline added, not subtracted"),
    "baseline-target-reward": Mutation("igrl_edu/algorithms/policy_gradient.py",
                                       "target = returns_fn(roll.rew, config.gamma, trajectory_ends(roll)).flatten().to(device)",
                                       "target = roll.rew.flatten().to(device)", "the baseline regressed on r_t, not the reward-to-go"),
    "gae-no-reset": Mutation("igrl_edu/algorithms/core.py", "running = delta[t] + gamma * gae_lambda * not_done[t] * running",
                             "running = delta[t] + gamma * gae_lambda * running", "GAE summed across episode ends"),
    "gae-truncation-as-termination": Mutation("igrl_edu/algorithms/core.py",
                                              "delta = td_residuals(rew, val, next_val, terminated, gamma)",
                                              "delta = td_residuals(rew, val, next_val, terminated | truncated, gamma)",
                                              "no bootstrap at a time limit"),
    "eq4-bootstrap-exponent": Mutation("igrl_edu/algorithms/core.py", "+ gamma ** (T - t) * last_val",
                                       "+ gamma ** (T - t + 1) * last_val", "eq. (4)'s bootstrap discounted one step too much"),
    "ratio-inverted": Mutation("igrl_edu/algorithms/ppo.py", "log_ratio = logp - batch.logp", "log_ratio = batch.logp - logp",
                               "R_t = pi_old / pi_theta"),
    # PPO's update and IBRL's reward hook, the pieces homework 3 and 4 compare a student's code with
    "ppo-update-no-zero-grad": Mutation("igrl_edu/algorithms/ppo.py", "optimizer.zero_grad(set_to_none=True)",
                                        "pass", "PPO's update without zero_grad: gradients pile up"),
    "ppo-update-no-shuffle": Mutation("igrl_edu/algorithms/ppo.py", "perm = torch.randperm(len(batch), generator=generator)",
                                      "perm = torch.arange(len(batch))", "PPO's minibatches never shuffled"),
    "ppo-update-no-grad-clip": Mutation("igrl_edu/algorithms/ppo.py",
                                        "grads = clip_gradients(policy_params, value_params, config.max_grad_norm, config.clip_grad)",
                                        "grads = (torch.zeros(()),) * 4", "PPO's update without gradient-norm clipping"),
    "ppo-value-loss-no-half": Mutation("igrl_edu/algorithms/ppo.py",
                                       "value_loss = 0.5 * ((value_fn(batch.obs) - batch.ret) ** 2).mean()",
                                       "value_loss = ((value_fn(batch.obs) - batch.ret) ** 2).mean()",
                                       "PPO's value loss without its 1/2"),
    "ppo-adv-not-normalised": Mutation("igrl_edu/algorithms/ppo.py", "adv = normalize(batch.adv) if config.norm_adv else batch.adv",
                                    "adv = batch.adv", "PPO's advantages never normalised"),
    "ppo-kl-k1": Mutation("igrl_edu/algorithms/ppo.py", "approx_kl = (ratio_minus_1 - log_ratio).mean()",
                          "approx_kl = (-log_ratio).mean()", "approx_kl as the k1 estimator (mean of -log R)"),
    "ibrl-hook-clipped-action": Mutation(
        "igrl_edu/algorithms/ibrl.py",
        "il.log_prob(il.normalize(obs[lo : lo + self.batch].to(device)), act[lo : lo + self.batch].to(device)).cpu()",
        "il.log_prob(il.normalize(obs[lo : lo + self.batch].to(device)), il.clip(act[lo : lo + self.batch].to(device))).cpu()",
        "pi_IL's density taken at the clipped action"),
    "ibrl-hook-no-normalize": Mutation(
        "igrl_edu/algorithms/ibrl.py",
        "il.log_prob(il.normalize(obs[lo : lo + self.batch].to(device)), act[lo : lo + self.batch].to(device)).cpu()",
        "il.log_prob(obs[lo : lo + self.batch].to(device), act[lo : lo + self.batch].to(device)).cpu()",
        "pi_IL fed the raw observation although it has statistics"),
    "expert-actor-labels-executed": Mutation(
        "igrl_edu/algorithms/runner.py",
        "return ExpertStep(np.clip(executed, space.low, space.high).astype(np.float32), label, expert_acted)",
        "return ExpertStep(np.clip(executed, space.low, space.high).astype(np.float32), "
        "np.clip(executed, space.low, space.high).astype(np.float32), expert_acted)",
        "DAgger's pieces record the executed action, not the expert's label"),
    # Lessons 01 and 02: the action box, the lane reward, the dashboard camera, the experts, cloning.
    "clip-brake-missing": Mutation("igrl_edu/envs/common.py", "0.0 if brake < 0.0 else (1.0 if brake > 1.0 else brake),",
                                   "brake,", "an action check that lets the brake leave [0, 1]"),
    "lane-reward-linear": Mutation("igrl_edu/envs/rewards.py", "centring = max(0.0, 1.0 - (offset / half_width) ** 2)",
                                   "centring = max(0.0, 1.0 - abs(offset / half_width))",
                                   "a lane reward whose centring term is linear, not quadratic, in the offset"),
    "camera-mirrored": Mutation("igrl_edu/envs/camera.py", "self.right_m[r0:] = t[r0:, None] * u[None, :]",
                                "self.right_m[r0:] = -t[r0:, None] * u[None, :]", "a dashboard camera that sees left as right"),
    "camera-pitch-up": Mutation("igrl_edu/envs/camera.py", "pitch = math.radians(cfg.pitch_deg)",
                                "pitch = -math.radians(cfg.pitch_deg)", "a dashboard camera tilted up instead of down"),
    "expert-variance-as-std": Mutation("igrl_edu/envs/experts.py", "self.std = float(np.sqrt(variance))",
                                       "self.std = float(variance)", "the Gaussian expert reading 0.05 as its standard deviation"),
    "lane-expert-steer-sign": Mutation("igrl_edu/envs/experts.py",
                                       "steer = float(np.clip(-delta / params.max_steer_angle, -1.0, 1.0))",
                                       "steer = float(np.clip(delta / params.max_steer_angle, -1.0, 1.0))",
                                       "the scripted driver steering away from its target point"),
    "il-no-update": Mutation("igrl_edu/algorithms/imitation.py", "optimizer.step()  # theta_{k+1} = theta_k - eta grad J",
                             "pass  # no update", "Algorithm 1 without its parameter update"),
    "dart-no-noise": Mutation("igrl_edu/algorithms/runner.py", "if self.exec_noise_std > 0:", "if False:",
                              "demonstrations that ignore exec_noise_std (no DART noise)"),
    # lessons 05 and 06
    "rri-freeze-ignored": Mutation("igrl_edu/algorithms/rri.py", "                p.requires_grad_(False)\n",
                                   "", "RRI's frozen layers left trainable"),
    "rri-warmup-trains-policy": Mutation("igrl_edu/algorithms/ppo.py",
                                         'loss = out["loss"] if train_policy else config.vf_coef * out["value_loss"]',
                                         'loss = out["loss"]', "a value warm-up that also trains the policy"),
    "rri-log-std-kept": Mutation("igrl_edu/algorithms/rri.py", "policy.log_std.data.fill_(config.init_log_std)",
                                 "pass", "RRI that ignores init_log_std (keeps the clone's fitted sigma)"),
    "bonus-not-added": Mutation("igrl_edu/algorithms/ppo.py", "rew = rew + bonus", "rew = rew",
                                "the reward bonus computed but never added to the reward"),
    # Lesson 09: DAgger and the frame stack of the from-pixels comparison
    "dagger-no-aggregation": Mutation("igrl_edu/algorithms/dagger.py", "data = new if data is None else data + new",
                                      "data = new", "DAgger that keeps only the last round's data"),
    "dagger-beta-ignored": Mutation("igrl_edu/algorithms/dagger.py", "learner = policy if beta < 1.0 else None",
                                    "learner = None", "DAgger whose rollouts are always the expert's (beta = 1)"),
    "camera-frames-frozen": Mutation("igrl_edu/envs/wrappers.py",
                                     "self._frames.append(obs)\n        return self.observation(obs), reward",
                                     "return self.observation(obs), reward", "a frame stack that never takes the new frame"),
    # lessons 07 and 08: the pieces the Fake CARLA and car-world reproductions rest on
    "ppo-std-not-trained": Mutation(
        "igrl_edu/algorithms/ppo.py",
        'groups = [{"params": [p for p in m.parameters() if p.requires_grad], "name": name}',
        'groups = [{"params": [p for p in m.parameters() if p.requires_grad and p is not policy.log_std], "name": name}',
        "PPO that never updates the policy's sigma"),
    "ibrl-lambda-ignored": Mutation(
        "igrl_edu/algorithms/ibrl.py", "bonus = ImitationBonus(il, config.bonus_lambda, bonus_fn=bonus_fn)",
        "bonus = ImitationBonus(il, 1.0, bonus_fn=bonus_fn)", "IBRL's trainer with lambda = 1 whatever the config says"),
    "rri-clone-sigma-dropped": Mutation(
        "igrl_edu/algorithms/rri.py", "        copy_weights(source, policy)  # pi_theta_0 = pi_theta_IL",
        "        copy_weights(source, policy)  # pi_theta_0 = pi_theta_IL\n        policy.log_std.data.zero_()",
        "RRI that drops the clone's sigma (restarts at sigma = 1)"),
    "eq8-throttle-target-0": Mutation("igrl_edu/envs/rewards.py", "TARGET_THROTTLE = 0.25", "TARGET_THROTTLE = 0.0",
                                      "eq. (8) whose throttle term rewards standing still (target 0, not 0.25)"),
    "eval-always-samples": Mutation(
        "igrl_edu/algorithms/runner.py", "runner.run(PolicyActor(policy, deterministic=deterministic), recorder",
        "runner.run(PolicyActor(policy, deterministic=False), recorder",
        "evaluate_policy samples actions when asked for the mean action"),
    # the headline claims of lessons 01-04 and 06-08, one mutation aimed at each
    "lane-task-never-ends": Mutation("igrl_edu/envs/car_world.py", "terminated = not on_road", "terminated = False",
                                     "a lane task whose episodes do not end off the road"),
    "snapshot-drops-velocity": Mutation("igrl_edu/envs/car_physics.py", "self.body.velocity = (float(vx), float(vy))",
                                        "self.body.velocity = (0.0, 0.0)",
                                        "a car snapshot that restores the pose but not the velocity"),
    "std-fit-on-training-pairs": Mutation("igrl_edu/algorithms/imitation.py",
                                          "held_out, (val_obs, val_act) if n_val else (obs, act))",
                                          "held_out, (obs, act))",
                                          "the clone's sigma fitted on its training pairs, not the held-out ones"),
    "baseline-skips-present-reward": Mutation("igrl_edu/algorithms/policy_gradient.py",
                                              'return rtg - roll.val if psi == "baseline" else rtg',
                                              'return rtg - roll.rew - roll.val if psi == "baseline" else rtg',
                                              "a baseline Psi_t that leaves out r_t (the reward-to-go from t + 1)"),
    "ppo-policy-never-trained": Mutation("igrl_edu/algorithms/ppo.py",
                                         'loss = out["loss"] if train_policy else config.vf_coef * out["value_loss"]',
                                         'loss = config.vf_coef * out["value_loss"]',
                                         "PPO whose updates train the critic only: the policy stays as initialised"),
    "throttle-not-clipped": Mutation("igrl_edu/policies/gaussian.py|igrl_edu/envs/car_world_vector.py",
                                     "return torch.clamp(act, self.action_low, self.action_high)\n---\n"
                                     "_LOW = ACTION_LOW.astype(np.float64)",
                                     "return torch.clamp(act, self.action_low - torch.tensor([0.0, 0.0, 1.0]), self.action_high)\n---\n"
                                     "_LOW = np.array([-1.0, 0.0, -np.inf])",
                                     "throttles below 0 sent to the car world unclipped (eq. 8 then charges them)"),
    "clip-grad-always-global": Mutation("igrl_edu/algorithms/ppo.py", 'if mode == "global":', "if True:",
                                        "PPO that clips one global norm over policy and value whatever clip_grad says"),
}


def run_notebook(notebook: str, package_dir: str, timeout: int) -> tuple:
    """(ok, cell index or None, last error line) of executing ``notebook`` with ``package_dir`` first on the path."""
    import nbformat
    from nbclient import NotebookClient
    from nbclient.exceptions import CellExecutionError

    nb = nbformat.read(notebook, as_version=4)
    env_path = os.environ.get("PYTHONPATH", "")
    os.environ["PYTHONPATH"] = package_dir + (os.pathsep + env_path if env_path else "")
    client = NotebookClient(nb, timeout=timeout, kernel_name="python3",
                            resources={"metadata": {"path": os.path.dirname(os.path.abspath(notebook))}})
    try:
        client.execute()
        return True, None, ""
    except CellExecutionError as err:
        for i, cell in enumerate(nb.cells):
            for out in cell.get("outputs", []) if cell.cell_type == "code" else []:
                if out.get("output_type") == "error":
                    return False, i, f"{out['ename']}: {out['evalue']}"[:300]
        return False, None, str(err).strip().splitlines()[-1]
    finally:
        os.environ["PYTHONPATH"] = env_path


def try_mutation(notebook: str, mutation: Mutation, timeout: int) -> tuple:
    with tempfile.TemporaryDirectory() as tmp:
        shutil.copytree(os.path.join(ROOT, "igrl_edu"), os.path.join(tmp, "igrl_edu"))
        olds, news = mutation.old.split("\n---\n"), mutation.new.split("\n---\n")
        files = mutation.file.split("|")
        files = files * len(olds) if len(files) == 1 else files
        for file, old, new in zip(files, olds, news):
            target = os.path.join(tmp, file)
            text = open(target).read()
            if text.count(old) != 1:
                raise SystemExit(f"{file}: the snippet occurs {text.count(old)} times, expected once: {old!r}")
            with open(target, "w") as f:
                f.write(text.replace(old, new))
        return run_notebook(notebook, tmp, timeout)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("notebook", nargs="?")
    parser.add_argument("mutations", nargs="*", help="names from --list")
    parser.add_argument("--list", action="store_true")
    parser.add_argument("--file"), parser.add_argument("--old"), parser.add_argument("--new")
    parser.add_argument("--timeout", type=int, default=600)
    args = parser.parse_args(argv)
    if args.list:
        for name, m in MUTATIONS.items():
            print(f"{name:30s} {m.file}: {m.what}")
        return 0
    todo = [(name, MUTATIONS[name]) for name in args.mutations]
    if args.file:
        todo.append(("custom", Mutation(args.file, args.old, args.new, "custom")))
    if not args.notebook or not todo:
        parser.error("give a notebook and at least one mutation (or --file/--old/--new)")
    missed = 0
    for name, mutation in todo:
        ok, cell, line = try_mutation(args.notebook, mutation, args.timeout)
        if ok:
            missed += 1
            print(f"MISSED  {name}: the lesson ran to the end with {mutation.what}")
        else:
            print(f"CAUGHT  {name}: cell {cell}: {line}")
    return 1 if missed else 0


if __name__ == "__main__":
    sys.exit(main())
