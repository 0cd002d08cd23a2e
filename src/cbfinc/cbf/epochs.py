"""One training epoch: shuffled mini-batches, one optimiser step each (every trainer's inner loop).

Shared by the barrier trainer (:mod:`cbfinc.cbf.train`) and behaviour cloning
(:mod:`cbfinc.imitation.train`): the order of the samples is drawn from the trainer's NumPy
generator (so a seeded run draws the same batches), the loss of each mini-batch comes from the
caller, which also records what it wants of it.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch


def train_epoch(model: torch.nn.Module, optimizer: torch.optim.Optimizer, n_samples: int,
                batch_size: int, rng: np.random.Generator,
                loss_of: Callable[[torch.Tensor], torch.Tensor]) -> None:
    """One pass over ``n_samples`` samples in the order ``rng.permutation(n_samples)``, in
    mini-batches of ``batch_size`` (the last one shorter): ``loss_of(index)`` gives the loss
    of the samples at the (B,) int64 tensor ``index``; its gradient makes one optimiser step.
    The model is in training mode throughout."""
    model.train()
    order = torch.from_numpy(rng.permutation(n_samples))
    for index in torch.split(order, batch_size):
        loss = loss_of(index)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
