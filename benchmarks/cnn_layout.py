"""The small CNN's memory layouts: the from-pixels quick preset's body in three layouts, side by side.

    python benchmarks/cnn_layout.py                 # 6 x 16 x 32 inputs (2 stacked 3 x 16 x 32 frames)
    python benchmarks/cnn_layout.py --repeats 7

Layouts of ``SmallCNNBody``'s convolutions:

- channels-first: input and weights in PyTorch's default (N, C, H, W) order;
- channels-last input: what the library does (``networks.CONV_MEMORY_FORMAT``): the input is
  stored pixel by pixel with its channels together, the weights stay as they are;
- channels-last input and weights: the convolutions' weights stored channels-last too, so that
  the kernels need not reorder them at every call.

For each, the CPU time of this thread (``time.thread_time``, one torch thread) per call at the
batch sizes PPO uses: 8 cars at collection (no gradient), the after-epoch pass over 1000 steps
(no gradient), a minibatch of 250 in the update (forward and backward). The calls of the three
layouts alternate, ``--repeats`` times; the table gives the best of them. Before timing, the
script says which layouts give the same outputs and gradients bit for bit.
"""
from __future__ import annotations

import argparse
import copy
import os
import sys
import time

import torch

REPO_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if REPO_ROOT not in sys.path:
    sys.path.insert(0, REPO_ROOT)

from igrl_edu.policies.networks import CONV_MEMORY_FORMAT, SmallCNNBody  # noqa: E402

#: (batch, with backward, calls per timing) of the three places PPO runs the CNN.
CASES = (("collection, 8 cars", 8, False, 300), ("after-epoch pass, 1000 steps", 1000, False, 10),
         ("update minibatch of 250, forward + backward", 250, True, 30))


def layouts(obs_shape):
    """name -> (B, C, H, W) -> (B, 64): the same weights in three layouts."""
    torch.manual_seed(0)
    library = SmallCNNBody(obs_shape)
    first, last_weights = copy.deepcopy(library), copy.deepcopy(library)
    last_weights.convs.to(memory_format=CONV_MEMORY_FORMAT)
    return {
        "channels-first": lambda x: first.fc(first.convs(x).flatten(1)),
        "channels-last input (the library)": library.forward,
        "channels-last input and weights": last_weights.forward,
    }, {"channels-first": first, "channels-last input (the library)": library,
        "channels-last input and weights": last_weights}


def per_call(fn, batch, obs_shape, backward, calls) -> float:
    x = torch.rand(batch, *obs_shape)
    start = time.thread_time()
    for _ in range(calls):
        if backward:
            fn(x).sum().backward()
        else:
            with torch.no_grad():
                fn(x)
    return (time.thread_time() - start) / calls


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--obs-shape", type=int, nargs=3, default=(6, 16, 32))
    p.add_argument("--repeats", type=int, default=5)
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    obs_shape = tuple(args.obs_shape)
    fns, modules = layouts(obs_shape)
    x = torch.rand(250, *obs_shape)
    outs = {}
    for name, fn in fns.items():
        out = fn(x)
        out.sum().backward()
        outs[name] = (out.detach(), [q.grad.clone() for q in modules[name].parameters()])
    ref_out, ref_grads = outs["channels-last input (the library)"]
    print(f"command: python {' '.join(sys.argv)}; torch {torch.__version__}, 1 thread; "
          f"load average {os.getloadavg()[0]:.2f}\n")
    for name, (out, grads) in outs.items():
        same = torch.equal(out, ref_out) and all(torch.equal(g, r) for g, r in zip(grads, ref_grads))
        diff = (out - ref_out).abs().max().item()
        print(f"{name}: outputs and gradients {'bit-identical to' if same else 'differ from'} the library's"
              + ("" if same else f" (largest output difference {diff:.1e})"))
    print("\n| call | " + " | ".join(fns) + " |")
    print("|---|" + "---|" * len(fns))
    for label, batch, backward, calls in CASES:
        best = {name: float("inf") for name in fns}
        for _ in range(args.repeats):
            for name, fn in fns.items():
                best[name] = min(best[name], per_call(fn, batch, obs_shape, backward, calls))
        lib = best["channels-last input (the library)"]
        print(f"| {label} | " + " | ".join(f"{1e6 * t:.0f} us ({t / lib:.2f})" for t in best.values()) + " |")
    print(f"\nCPU time per call, best of {args.repeats}; in brackets, relative to the library's layout. "
          f"Load average {os.getloadavg()[0]:.2f} after.")
    return 0


if __name__ == "__main__":
    sys.exit(main())
