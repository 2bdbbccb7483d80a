"""The training losses over the networks' slot scores (B, S): the paper's hinge, its pending-only form, the
softmax cross-entropy over the pending slots, the Plackett-Luce loss of the oracle's whole order (with
or without the rule's exact ties), and the distance head's smooth L1. core.learn.loss_fn picks one by
preset and settings.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F


def hinge_loss(scores, target, n_slots):
    """The paper's loss: mean over slots of max(0, 1 - y_hat * y), y = +1 for the oracle's slot, -1 elsewhere."""
    y = -torch.ones_like(scores)
    y[torch.arange(len(target)), target] = 1.0
    return F.relu(1 - scores * y).mean()


def pending_hinge(scores, order):
    """The same hinge over the pending slots only: +1 for the oracle's choice (order[:, 0]), -1 for the rest."""
    at_pending = scores.gather(1, order)                                   # (B, P)
    return hinge_loss(at_pending, torch.zeros(len(order), dtype=torch.long, device=order.device), order.shape[1])


def masked_ce(scores, target, pending_mask):
    """Cross-entropy of the softmax over the pending slots only."""
    return F.cross_entropy(scores.masked_fill(~pending_mask, -1e4), target)


def ranked_ce(scores, order, pending_mask, depth: int = 0, ties=None):
    """Plackett-Luce loss of the oracle's whole order of the pending slots: the cross-entropy of each
    next choice among the slots still pending (order (B, P); the last choice is forced, so P - 1 terms).
    `depth` > 0 keeps only the first `depth` choices: the decision's own term then weighs as much at 70
    pending tasks as at 5, instead of 1/69 of the loss.

    `ties` (B, P), beside `order` (oracle.key_groups): each term's target is then every still-pending slot
    that the rule ranks exactly equal to the next choice, and the term is minus the log of their summed
    probability (ranked_ce_ties). The oracle breaks such ties by slot index, which no path or traffic on
    the floor shows; with them, the network is not taught that index. Without ties it is the plain loss."""
    depth = max(1, order.shape[1] - 1 if depth <= 0 else min(depth, order.shape[1] - 1))
    if ties is not None:
        return ranked_ce_ties(scores, order, pending_mask, depth, ties)
    mask, loss = pending_mask.clone(), 0.0
    rows = torch.arange(len(order))
    for k in range(depth):
        loss = loss + F.cross_entropy(scores.masked_fill(~mask, -1e4), order[:, k])
        mask[rows, order[:, k]] = False
    return loss / depth


def ranked_ce_ties(scores, order, pending_mask, depth: int, ties):
    """ranked_ce with ties, every term at once rather than one pass per choice (a 70-task order would take 69).

    Term k: logsumexp of the slots still pending at step k (the order's positions k.. and any pending slot
    the order leaves out: retrain truncates it) minus logsumexp of those tied with position k. An order
    padded past a state's pending count (retrain's, by repeating its last slot) has its padding left out."""
    b, p = order.shape
    neg = torch.finfo(scores.dtype).min
    at = scores.gather(1, order)                                           # (B, P) the order's scores
    real = torch.arange(p, device=order.device)[None, :] < pending_mask.sum(1, keepdim=True)
    at = at.masked_fill(~real, neg)
    listed = torch.zeros_like(pending_mask).scatter_(1, order, True)
    rest = scores.masked_fill(~(pending_mask & ~listed), neg).logsumexp(1, keepdim=True)   # (B, 1) never listed
    later = at.flip(1).logcumsumexp(1).flip(1)                             # (B, P) over positions k..P-1
    denominator = torch.logaddexp(later, rest)
    # The tied positions of a term are k and the next ones of its group: groups run along the order.
    width = int(torch.zeros(b, p, dtype=torch.long, device=order.device).scatter_add_(
        1, ties, torch.ones_like(ties)).max())
    pad_at = F.pad(at, (0, width - 1), value=neg)
    pad_ties = F.pad(ties, (0, width - 1), value=-1)
    window = torch.stack([pad_at[:, d:d + p].masked_fill(pad_ties[:, d:d + p] != ties, neg)
                          for d in range(width)], 2)                       # (B, P, width)
    terms = (denominator - window.logsumexp(2)).masked_fill(~real, 0.0)   # 0 past the pending count
    return terms[:, :depth].sum(1).mean() / depth


# smooth L1's beta on distances over the floor's largest: quadratic only within this fraction of it (a
# metre on a floor whose longest path is 100 m), linear beyond, so that large errors do not dominate and
# the gradient stays strong down to that scale (beta 1 would make it a plain MSE on targets in [0, 1]).
DISTANCE_BETA = 0.01


def distance_loss(pred, target):
    """Smooth L1 between the distance head's predictions and the path distances (B, P), both over the
    floor's largest finite distance, over the pairs with a finite target."""
    ok = torch.isfinite(target)
    return F.smooth_l1_loss(pred[ok], target[ok], beta=DISTANCE_BETA) if ok.any() else pred.sum() * 0.0
