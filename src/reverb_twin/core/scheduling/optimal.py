"""The exact minimum-power schedule, the scheduler of the `optimal` scheme (issue 11).

Algorithm 1 meets the requirement with the least-noisy SAs, whatever their power. This scheduler
reads the paper's problem (eq. scheduling_problem) with eq. glob_qos as a hard constraint and the
power of eq. power_require (Lemma 1) as the objective, and solves it exactly, per episode::

    minimize_Q  sum_{m in Q} p_m    subject to  |Q| <= C,  [Psi(Q)]_kk <= xi_bar_k^2 for every k,

    Psi(Q) = (Psi_pr^-1 + J(Q))^-1 = (I + Psi_pr J(Q))^-1 Psi_pr,   J(Q) = sum_{m in Q} J_m,

with J_m = H_m^T C_w_m^-1 H_m the information of SA m's reading: Psi(Q) is the posterior of
eq. pos_variance (the second form also holds for a singular prior). Where no Q meets the
requirement, it takes the Q with the least r(Q) = max_k [Psi(Q)]_kk / xi_bar_k^2 (the requirement
as nearly met as the C slots allow) and, among those, the least power.

Ties, precisely. An r within a relative :data:`TIE_RTOL` of the least r counts as equal to it, so
that rounding does not decide: an infeasible episode gets the least-power Q among those with
r(Q) <= (1 + TIE_RTOL) min r. A tie in total power itself (only SAs with equal powers, i.e. at
equal distances, make one) goes to the set the search meets first; the search order depends on
the inputs alone, so the schedule is deterministic.

Both searches rest on one fact: adding an SA never raises any [Psi]_kk (J_m is PSD), so a set
that meets the requirement still does with more SAs, and the posterior with every SA still
available bounds what any extension of a set can reach.

- **Unit rows** (every J_m has at most one non-zero entry, on its diagonal: SA m reads one
  feature, as in the paper's network). Psi(Q) depends on Q only through the per-feature
  information sums lambda_k(Q) = sum_{m in Q reading k} [J_m]_kk. Once per network, each
  feature's SA subsets are enumerated and only the Pareto-best kept (no other subset has at most
  as many SAs, at most the power and at least the information). For every combination of those
  subsets over all features but L (the feature with the most SAs), the least lambda_L meeting
  the requirement has a closed form (a rank-one update), and the cheapest subset of L's SAs with
  that much information within the SAs left is a binary search in a table sorted by information.
  The least r uses the top-c_k SAs of each feature by information, over the counts c_k with
  sum c_k = min(C, M). All of it is vectorized over episodes and combinations.
- **Otherwise**: a depth-first branch and bound over the SAs in increasing power, shared by the
  episodes of the batch (each episode prunes its own branches), from Algorithm 1's set as the
  first incumbent: a branch ends when its set meets the requirement (more SAs only cost more),
  when its power plus the next SA's reaches the best found, or when even every remaining SA's
  information would not meet the requirement. It is exponential in the worst case (about 10 s
  for 200 episodes of M = 20 SAs with dense H at C = 10, here) and stops with a ValueError
  after :data:`MAX_NODES` nodes.

``order`` lists each episode's SAs by increasing power (ties to the lower index): the search
has no order of choice. The posterior is left to the twin's EKF update of the chosen mask.
"""

from __future__ import annotations

import functools
import weakref
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import TypeVar

import numpy as np

from reverb_twin.core import ekf
from reverb_twin.core.radio.sensors import SensorNetwork
from reverb_twin.core.scheduling.base import Schedule, check_inputs, meets_requirement
from reverb_twin.core.scheduling.voi import voi_schedule

T = TypeVar("T")

TIE_RTOL = 1e-12
"""Ratios r within this relative distance of the least count as ties (rounding is ~1e-16)."""
MAX_COMBINATIONS = 1 << 16
"""The unit-row search holds at most this many Pareto subsets or combinations of them (and count
vectors); a network that needs more takes the branch and bound."""
MAX_NODES = 200_000
"""The branch and bound gives up (ValueError) after this many nodes in one search (~20 s)."""
BLOCK = 1 << 18
"""Episodes x combinations per vectorized block, which bounds its memory (~ 8 K^2 MB)."""


def optimal_schedule(
    prior_cov: np.ndarray,
    network: SensorNetwork,
    xi2_bar: np.ndarray,
    max_sensors: int,
    rng: np.random.Generator | None = None,
) -> Schedule:
    """The exact minimum-power schedule (module docstring), for a batch of episodes.

    ``network.power_w`` holds the SAs' Lemma 1 powers (the twin's network and a config's have
    them). ``rng`` is unused: the search is deterministic.
    """
    check_inputs(prior_cov, network, xi2_bar, max_sensors)
    if network.power_w is None:
        raise ValueError(
            "optimal_schedule needs each SA's Lemma 1 power in network.power_w (a config's "
            "network and the twin's have it; SensorNetwork.with_power sets it)"
        )
    b, m = len(prior_cov), network.n_sensors
    mask = np.zeros((b, m), dtype=bool)
    rows = np.flatnonzero(~meets_requirement(prior_cov, xi2_bar))  # the others need nobody
    unit = _cached(network, ("unit", max_sensors), lambda: _make_unit_plan(network, max_sensors))
    if unit is not None:
        for block in _blocks(rows, len(unit.combo_count)):
            mask[block] = _unit_search(unit, prior_cov[block], xi2_bar[block], max_sensors)
    elif len(rows):
        plan = _cached(network, "tree", lambda: _make_tree_plan(network))
        start = voi_schedule(prior_cov[rows], network, xi2_bar[rows], max_sensors)
        mask[rows] = _tree_search(plan, prior_cov[rows], xi2_bar[rows], max_sensors, start)
    order = _by_power(mask, network.power_w, max_sensors)
    return Schedule(mask=mask, order=order, prior_cov=prior_cov, network=network)


def _by_power(mask: np.ndarray, power: np.ndarray, max_sensors: int) -> np.ndarray:
    """(B, C): each episode's SAs in increasing power (ties to the lower index), -1 padded."""
    rank = np.argsort(power, kind="stable")
    chosen = mask[:, rank]
    first = np.argsort(~chosen, axis=1, kind="stable")[:, :max_sensors]
    order = np.full((len(mask), max_sensors), -1, dtype=np.int64)
    order[:, : first.shape[1]] = np.where(
        np.take_along_axis(chosen, first, axis=1), rank[first], -1
    )
    return order


def _blocks(rows: np.ndarray, width: int) -> list[np.ndarray]:
    """``rows`` in blocks of at most BLOCK / width episodes."""
    size = max(1, BLOCK // max(width, 1))
    return [rows[i : i + size] for i in range(0, len(rows), size)]


# --------------------------------------------------------------------------------------------
# What the searches need of a network, computed once per network (and C)
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class _UnitPlan:
    """The unit-row search's tables (module docstring)."""

    top_info: tuple[np.ndarray, ...]  # per feature k: (n_k + 1,) info of its top-c SAs, c = 0..n_k
    top_sas: tuple[np.ndarray, ...]  # per feature k: its SAs by decreasing information
    counts: np.ndarray  # (W, K): the counts c_k <= n_k with sum c_k = min(C, M)
    last: int  # L, the feature whose subsets are looked up rather than enumerated
    combo_count: np.ndarray  # (V,) SAs in each combination of the other features' subsets
    combo_power: np.ndarray  # (V,) their power [W]
    combo_info: np.ndarray  # (V, K) their information per feature (0 for L)
    combo_members: np.ndarray  # (V, M) bool
    table_info: tuple[np.ndarray, ...]  # per budget b = 0..min(C, n_L): info of L's subsets of
    table_power: tuple[np.ndarray, ...]  # <= b SAs ascending; the least power with at least that
    table_subset: tuple[np.ndarray, ...]  # info and which subset has it (past the end: none)
    last_members: np.ndarray  # (N_L + 1, M) bool: L's Pareto subsets, then an empty one


@dataclass(frozen=True)
class _TreePlan:
    """What the branch and bound needs of a network."""

    sas: np.ndarray  # (M',) the SAs with any information, by increasing power
    power: np.ndarray  # (M',) their power
    rest: np.ndarray  # (M' + 1, K, K): rest[i] = sum of J over sas[i:]
    H_t: np.ndarray  # (D, K, M') batch-last, for ekf.joseph_step
    R_t: np.ndarray  # (D, D, M')
    n_sensors: int


_CACHE: dict[int, tuple[weakref.ref, dict]] = {}


def _cached(network: SensorNetwork, key: object, build: Callable[[], T]) -> T:
    """``build()``, computed once per network and ``key`` while the network lives (a network is
    immutable)."""
    entry = _CACHE.get(id(network))
    if entry is None or entry[0]() is not network:
        forget = functools.partial(_CACHE.pop, id(network), None)
        entry = (weakref.ref(network, lambda _: forget()), {})
        _CACHE[id(network)] = entry
    if key not in entry[1]:
        entry[1][key] = build()
    return entry[1][key]


def _make_tree_plan(network: SensorNetwork) -> _TreePlan:
    info = network.information
    useful = np.flatnonzero(np.any(info != 0, axis=(1, 2)))  # an SA that reads nothing never helps
    sas = useful[np.argsort(network.power_w[useful], kind="stable")]
    rest = np.concatenate([np.cumsum(info[sas][::-1], axis=0)[::-1], np.zeros_like(info[:1])])
    return _TreePlan(
        sas=sas,
        power=network.power_w[sas],
        rest=rest,
        H_t=ekf.batch_last(network.H[sas]),
        R_t=ekf.batch_last(network.noise_cov[sas]),
        n_sensors=network.n_sensors,
    )


def _make_unit_plan(network: SensorNetwork, c: int) -> _UnitPlan | None:
    """The unit-row tables for capacity ``c``, or None where the network has no unit rows or
    needs more than MAX_COMBINATIONS of anything."""
    info, power, (m, k) = network.information, network.power_w, network.measures.shape
    nonzero = info != 0
    if np.any(nonzero & ~np.eye(k, dtype=bool)) or np.any(nonzero.sum(axis=(1, 2)) > 1):
        return None
    diag = np.diagonal(info, axis1=1, axis2=2)  # (M, K), one non-zero per row at most
    reads = [np.flatnonzero(diag[:, j] > 0) for j in range(k)]
    sizes = [len(r) for r in reads]
    counts = _count_vectors(sizes, min(c, sum(sizes)))
    if counts is None:
        return None
    last = int(np.argmax(sizes))
    value = diag.max(axis=1)  # the information of each SA on the feature it reads
    top = [r[np.argsort(-value[r], kind="stable")] for r in reads]
    frontiers = [_frontier(r, power, value, m, c) for r in reads]
    if any(f is None for f in frontiers):
        return None
    # The other features' Pareto subsets, crossed (count, power, info per feature, members).
    count, total, per_feature = np.zeros(1, np.int64), np.zeros(1), np.zeros((1, k))
    members = np.zeros((1, m), dtype=bool)
    for j in range(k):
        if j == last:
            continue
        n, p, lam, mem = frontiers[j]
        a, z = np.repeat(np.arange(len(count)), len(n)), np.tile(np.arange(len(n)), len(count))
        fits = count[a] + n[z] <= c
        a, z = a[fits], z[fits]
        count, total = count[a] + n[z], total[a] + p[z]
        per_feature = per_feature[a]
        per_feature[:, j] = lam[z]
        members = members[a] | mem[z]
        if len(count) > MAX_COMBINATIONS:
            return None
    n, p, lam, mem = frontiers[last]
    tables = [_cheapest_with_info(n <= b, p, lam) for b in range(min(c, sizes[last]) + 1)]
    return _UnitPlan(
        counts=counts,
        top_info=tuple(np.concatenate([[0.0], np.cumsum(value[t])]) for t in top),
        top_sas=tuple(top),
        last=last,
        combo_count=count,
        combo_power=total,
        combo_info=per_feature,
        combo_members=members,
        table_info=tuple(t[0] for t in tables),
        table_power=tuple(t[1] for t in tables),
        table_subset=tuple(t[2] for t in tables),
        last_members=np.concatenate([mem, np.zeros((1, m), dtype=bool)]),
    )


def _frontier(sas: np.ndarray, power: np.ndarray, value: np.ndarray, m: int, c: int):
    """The Pareto subsets of ``sas`` of at most ``c`` SAs: size (N,), power, information and
    members (N, M); None if there are more than MAX_COMBINATIONS.

    Built one SA at a time, pruning as it goes: a subset beaten by another stays beaten when
    the same SAs join both, so no pruned subset could have grown into a Pareto one.
    """
    count, total, info = np.zeros(1, np.int64), np.zeros(1), np.zeros(1)
    bits = np.zeros((1, len(sas)), dtype=bool)
    for i, sa in enumerate(sas):
        grown = bits.copy()
        grown[:, i] = True
        fits = count < c
        count = np.concatenate([count, count[fits] + 1])
        total = np.concatenate([total, total[fits] + power[sa]])
        info = np.concatenate([info, info[fits] + value[sa]])
        bits = np.concatenate([bits, grown[fits]])
        keep = _pareto(count, total, info)
        count, total, info, bits = count[keep], total[keep], info[keep], bits[keep]
        if len(count) > MAX_COMBINATIONS:
            return None
    members = np.zeros((len(bits), m), dtype=bool)
    members[:, sas] = bits
    return count, total, info, members


def _pareto(count: np.ndarray, power: np.ndarray, info: np.ndarray) -> np.ndarray:
    """The subsets no other beats: none with at most the SAs, at most the power and at least the
    information (of equal ones, the first). Replacing a beaten subset by its better keeps a
    schedule within C, meeting the requirement, at no more power."""
    # By power, then more information, then fewer SAs: all that precede a subset have at most
    # its power, and it survives only with more information than each of those with at most
    # its SAs.
    order = np.lexsort((count, -info, power))
    count, info = count[order], info[order]
    keep = np.zeros(len(order), dtype=bool)
    for n in np.unique(count):
        seen = np.where(count <= n, info, -np.inf)
        before = np.maximum.accumulate(np.concatenate([[-np.inf], seen[:-1]]))
        keep |= (count == n) & (info > before)
    return np.sort(order[keep])


def _cheapest_with_info(allowed: np.ndarray, power: np.ndarray, info: np.ndarray):
    """For the subsets ``allowed``: their information ascending, the least power among those with
    at least each, and which subset has it; a sentinel (inf power, subset -1) past the end."""
    index = np.flatnonzero(allowed)
    index = index[np.lexsort((power[index], info[index]))]
    reverse = power[index][::-1]
    least = np.minimum.accumulate(reverse)
    where = np.maximum.accumulate(np.where(reverse == least, np.arange(len(reverse)), 0))
    which = index[::-1][where][::-1]
    return (
        info[index],
        np.concatenate([least[::-1], [np.inf]]),
        np.concatenate([which, [-1]]),
    )


# --------------------------------------------------------------------------------------------
# The unit-row search
# --------------------------------------------------------------------------------------------
def _with_information(prior: np.ndarray, lam: np.ndarray) -> np.ndarray:
    """Psi = (Psi_pr^-1 + diag(lambda))^-1 as (K, K, B, V), for priors (B, K, K) and per-feature
    information lambda (V, K): one rank-one update per feature,
    Psi <- Psi - lambda_k Psi e_k e_k^T Psi / (1 + lambda_k Psi_kk)."""
    psi = np.moveaxis(prior, 0, -1)[..., None]  # (K, K, B, 1)
    for j in range(lam.shape[1]):
        if not lam[:, j].any():
            continue
        col = psi[:, j]
        psi = psi - lam[:, j] * col[:, None] * col[None, :] / (1.0 + lam[:, j] * psi[j, j])
    return np.broadcast_to(psi, (*psi.shape[:3], len(lam)))


def _least_last_information(psi: np.ndarray, target: np.ndarray, last: int) -> np.ndarray:
    """(B, V): the least lambda_L that brings every [Psi]_kk to target_k (B, K), inf if none.

    With lambda_L added, [Psi]_kk = Psi_kk - lambda Psi_kL^2 / (1 + lambda Psi_LL), so with the
    excess e = Psi_kk - target_k > 0 it needs lambda (Psi_kL^2 - e Psi_LL) >= e.
    """
    need = np.zeros(psi.shape[2:])
    for k in range(psi.shape[0]):
        excess = psi[k, k] - target[:, k, None]
        slope = psi[k, last] ** 2 - excess * psi[last, last]
        with np.errstate(divide="ignore", invalid="ignore"):
            need_k = np.where(slope > 0, excess / slope, np.inf)
        need = np.maximum(need, np.where(excess > 0, need_k, 0.0))
    return need


def _count_vectors(sizes: list[int], total: int) -> np.ndarray | None:
    """(W, K): every c with 0 <= c_k <= sizes[k] and sum c = total; None if W would exceed
    MAX_COMBINATIONS."""
    vectors = np.zeros((1, 0), dtype=np.int64)
    for j, size in enumerate(sizes):
        left = sum(sizes[j + 1 :])  # what the later features can still take
        used = vectors.sum(axis=1)
        low, high = np.maximum(total - used - left, 0), np.minimum(total - used, size)
        reps = np.maximum(high - low + 1, 0)
        if reps.sum() > MAX_COMBINATIONS:
            return None
        rows = np.repeat(np.arange(len(vectors)), reps)
        first = np.repeat(np.cumsum(reps) - reps, reps)
        vectors = np.column_stack([vectors[rows], low[rows] + np.arange(len(rows)) - first])
    return vectors


def _unit_search(plan: _UnitPlan, prior: np.ndarray, xi2_bar: np.ndarray, c: int) -> np.ndarray:
    """The optimal masks (B, M) of episodes whose prior misses the requirement."""
    b, k = xi2_bar.shape
    sizes = [len(t) for t in plan.top_sas]
    # The least ratio: the top-c_k SAs of each feature, the counts filling min(C, M) slots.
    counts = plan.counts
    lam = np.stack([plan.top_info[j][counts[:, j]] for j in range(k)], axis=1)
    psi = _with_information(prior, lam)
    variance = np.stack([psi[j, j] for j in range(k)], axis=-1)  # (B, W, K)
    ratio = np.max(variance / xi2_bar[:, None, :], axis=-1)  # (B, W): r of each count vector
    best_counts = np.argmin(ratio, axis=1)
    least = ratio[np.arange(b), best_counts]
    scale = np.where(least <= 1.0, 1.0, least * (1.0 + TIE_RTOL))
    target = xi2_bar * scale[:, None]
    # The least power meeting the target: each combination, then L's cheapest subset.
    psi = _with_information(prior, plan.combo_info)
    need = _least_last_information(psi, target, plan.last)
    budget = np.minimum(c - plan.combo_count, sizes[plan.last])
    power = np.full(need.shape, np.inf)
    subset = np.full(need.shape, -1)
    for n in np.unique(budget[budget >= 0]):
        cols = np.flatnonzero(budget == n)
        at = np.searchsorted(plan.table_info[n], need[:, cols])
        power[:, cols] = plan.combo_power[cols] + plan.table_power[n][at]
        subset[:, cols] = plan.table_subset[n][at]
    best = np.argmin(power, axis=1)
    rows = np.arange(b)
    mask = plan.combo_members[best] | plan.last_members[subset[rows, best]]
    # Rounding could in principle leave no set within the target: keep the least-ratio set.
    lost = ~np.isfinite(power[rows, best])
    for r in np.flatnonzero(lost):
        mask[r] = False
        for j in range(k):
            mask[r, plan.top_sas[j][: counts[best_counts[r], j]]] = True
    return mask


# --------------------------------------------------------------------------------------------
# The general search: branch and bound
# --------------------------------------------------------------------------------------------
def _add(plan: _TreePlan, cov: np.ndarray, i: int) -> np.ndarray:
    """Batch-last posteriors (K, K, n) with SA plan.sas[i] folded in (Joseph form)."""
    return ekf.joseph_step(None, cov, plan.H_t[..., i : i + 1], plan.R_t[..., i : i + 1], None)[1]


def _variances_with(cov: np.ndarray, info: np.ndarray) -> np.ndarray:
    """(n, K): diag((I + Psi J)^-1 Psi) for batch-last Psi (K, K, n) and information J (K, K)."""
    psi = np.moveaxis(cov, -1, 0)
    post = np.linalg.solve(np.eye(len(info)) + psi @ info, psi)
    return np.diagonal(post, axis1=1, axis2=2)


def _tree_search(
    plan: _TreePlan, prior: np.ndarray, xi2_bar: np.ndarray, c: int, start: Schedule
) -> np.ndarray:
    """The optimal masks (B, M) by branch and bound: the least ratio first (which also says
    whether the requirement can be met), then the least power within (1 + TIE_RTOL) of it.

    ``start`` (Algorithm 1's schedule) is the first incumbent of the ratio search, and the
    least-ratio set the first of the power search (it meets that target): with a good set
    known from the start, far more branches are pruned.
    """
    ratio = np.max(np.diagonal(start.posterior, axis1=1, axis2=2) / xi2_bar, axis=1)
    ratio, fallback = _least_ratio(plan, prior, xi2_bar, c, ratio, start.mask[:, plan.sas])
    scale = np.where(ratio <= 1.0, 1.0, ratio * (1.0 + TIE_RTOL))
    chosen = _least_power(plan, prior, xi2_bar * scale[:, None], c, fallback)
    mask = np.zeros((len(prior), plan.n_sensors), dtype=bool)
    mask[:, plan.sas] = chosen
    return mask


def _node_budget(plan: _TreePlan, c: int) -> Iterator[int]:
    """Count a search's nodes; past MAX_NODES, a ValueError saying what to do."""
    yield from range(MAX_NODES)
    raise ValueError(
        f"optimal_schedule: the exact search over these {len(plan.sas)} SAs with C = {c} "
        f"passed {MAX_NODES} branch-and-bound nodes (the fast search needs SAs that each read "
        "one feature); use fewer SAs, a smaller twin.max_sensors, or another scheme"
    )


def _least_power(
    plan: _TreePlan, prior: np.ndarray, target: np.ndarray, c: int, start: np.ndarray
) -> np.ndarray:
    """Per episode, the least-power set (B, M') over plan.sas of at most c SAs meeting
    ``target`` (B, K), given sets ``start`` (B, M') that meet it."""
    b, m = len(prior), len(plan.sas)
    best, chosen = start @ plan.power, start.copy()
    # A node: the next SA to decide, the set so far, its power, posteriors, episodes still in.
    stack = [(0, (), 0.0, ekf.batch_last(prior), np.arange(b))]
    for _ in _node_budget(plan, c):
        if not stack:
            break
        i, path, power, cov, rows = stack.pop()
        met = np.all(np.diagonal(cov, axis1=0, axis2=1) <= target[rows], axis=1)
        won = met & (power < best[rows])
        best[rows[won]] = power
        chosen[rows[won]] = np.isin(np.arange(m), path)
        if i == m or len(path) == c:
            continue
        go = ~met & (power + plan.power[i] < best[rows])  # met: more SAs only cost more
        if go.any():
            reach = _variances_with(cov[..., go], plan.rest[i]) <= target[rows[go]]
            go[go] = np.all(reach, axis=1)  # not even every remaining SA would meet it
        if not go.any():
            continue
        cov, rows = cov[..., go], rows[go]
        stack.append((i + 1, path, power, cov, rows))  # without SA i, searched second
        stack.append((i + 1, (*path, i), power + plan.power[i], _add(plan, cov, i), rows))
    return chosen


def _least_ratio(
    plan: _TreePlan,
    prior: np.ndarray,
    xi2_bar: np.ndarray,
    c: int,
    ratio: np.ndarray,
    start: np.ndarray,
):
    """Per episode, the least r = max_k [Psi]_kk / xi_bar_k^2 over sets of at most c SAs, and a set
    with it (B, M'), starting from sets ``start`` (B, M') of ratio ``ratio`` (B,). An episode
    stops searching once some set meets the requirement (r <= 1): then only the power search
    matters."""
    b, m = len(prior), len(plan.sas)
    best, chosen = ratio.copy(), start.copy()
    stack = [(0, (), ekf.batch_last(prior), np.arange(b))]
    for _ in _node_budget(plan, c):
        if not stack:
            break
        i, path, cov, rows = stack.pop()
        ratio = np.max(np.diagonal(cov, axis1=0, axis2=1) / xi2_bar[rows], axis=1)
        won = ratio < best[rows]
        best[rows[won]] = ratio[won]
        chosen[rows[won]] = np.isin(np.arange(m), path)
        if i == m or len(path) == c:
            continue
        go = best[rows] > 1.0
        if go.any():
            reach = np.max(_variances_with(cov[..., go], plan.rest[i]) / xi2_bar[rows[go]], axis=1)
            go[go] = reach < best[rows[go]]  # no extension could beat the best
        if not go.any():
            continue
        cov, rows = cov[..., go], rows[go]
        stack.append((i + 1, path, cov, rows))
        stack.append((i + 1, (*path, i), _add(plan, cov, i), rows))
    return best, chosen
