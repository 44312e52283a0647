"""What a seed ensemble's training steps cost: its members one after another, or stacked into
one pass (issue 27 item 5: the ensemble at <= 1.5x one model).

    python bench/ensemble_pass.py --members K --mode sequential|stacked [--steps N]

One process trains the default transfer model (resnet1d on the order input of 201 bins,
CWRU's 10-revolution windows, 4 classes) for N Adam steps of 64 random windows per member,
at the CLI's default torch threads (`diagnosis.threads.default_threads`):

- sequential: each member its own step, as `diagnosis transfer --members K` trains them;
- stacked: the K members' parameters and batch-norm buffers stacked (`torch.func.
  stack_module_state`) and one step of the sum of their losses through `torch.func.vmap` of
  the model (convolutions batched over the members: one pass of each batch through K times
  the channels), each member its own windows.

Time it as whole processes side by side (e.g. `/usr/bin/time -v` on each mode in turn); it
prints the mean step time after two warm-up steps, and, stacked, how far the stacked members'
parameters are after the steps from the same members trained one after another (the two are
one computation in exact arithmetic; in floating point the sums' order differs).
"""

import argparse
import copy
import time

import torch
from torch.func import functional_call, stack_module_state, vmap

from diagnosis.models import build_model
from diagnosis.threads import default_threads

CONFIG = {"in_channels": 1, "n_classes": 4, "input_length": 201}
BATCH = 64
WARMUP = 2


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--members", type=int, default=3)
    parser.add_argument("--mode", choices=("sequential", "stacked"), default="sequential")
    parser.add_argument("--steps", type=int, default=30)
    args = parser.parse_args()
    torch.set_num_threads(default_threads())
    members = [build_model("resnet1d", CONFIG, seed=seed) for seed in range(args.members)]
    stacked = [copy.deepcopy(member) for member in members]
    draws = torch.Generator().manual_seed(0)
    batches = [
        (
            torch.randn(args.members, BATCH, 1, CONFIG["input_length"], generator=draws),
            torch.randint(0, CONFIG["n_classes"], (args.members, BATCH), generator=draws),
        )
        for _ in range(args.steps + WARMUP)
    ]
    optimizers = [torch.optim.Adam(member.parameters()) for member in members]

    def one_by_one(x, y):
        for k, (member, optimizer) in enumerate(zip(members, optimizers, strict=True)):
            loss = torch.nn.functional.cross_entropy(member(x[k]), y[k])
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()

    if args.mode == "sequential":
        step = one_by_one
    else:
        template = copy.deepcopy(stacked[0]).to("meta")
        parameters, buffers = stack_module_state(stacked)
        optimizer = torch.optim.Adam(list(parameters.values()))

        def forward(p, b, x):
            return functional_call(template, (p, b), (x,))

        def step(x, y):
            logits = vmap(forward)(parameters, buffers, x)
            loss = sum(
                torch.nn.functional.cross_entropy(logits[k], y[k]) for k in range(args.members)
            )
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()

    for x, y in batches[:WARMUP]:
        step(x, y)
    started = time.perf_counter()
    for x, y in batches[WARMUP:]:
        step(x, y)
    seconds = (time.perf_counter() - started) / args.steps
    print(
        f"{args.mode}, {args.members} member(s), {torch.get_num_threads()} torch thread(s): "
        f"{1e3 * seconds:.1f} ms per step"
    )
    if args.mode == "stacked":
        for x, y in batches:
            one_by_one(x, y)
        gap = max(
            (parameters[name][k] - dict(member.named_parameters())[name]).abs().max().item()
            for k, member in enumerate(members)
            for name in parameters
        )
        print(f"largest parameter difference from the members trained one by one: {gap:.2e}")


if __name__ == "__main__":
    main()
