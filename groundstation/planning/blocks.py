"""Block refinement: the joint SCP on blocks of vehicles in turn, the rest fixed (method ``blocks``).

The decoupled plan (``decoupled.py``) is collision-free but leaves each avoidance to whichever
vehicle was planned later: at 100-200 vehicles its effort was 12-78 % above the joint SCP's. The
joint SCP shares every avoidance, but its QP's KKT factor fills in with the coupling rows (one
200-vehicle QP: 47 ms per interior-point iteration without pair rows, 145 ms with 1,253, 328 ms
with 3,181), so refining the decoupled plan jointly took 90 s at 200 vehicles.

Block refinement is block-coordinate descent with joint blocks. Each round

1. partitions the vehicles that are close to another (pair-steps within ``COUPLING_FACTOR`` R)
   into blocks of at most ``BLOCK_SIZE`` that cut few close pairs (``coupling_blocks``: recursive
   spectral bisection of the graph whose edges count the close pair-steps, those the last round
   cut weighted ``CUT_BOOST``);
2. re-plans each block with the joint SCP (``BLOCK_ITERATIONS`` iterations), every vehicle
   outside it fixed as a moving obstacle. The blocks go in twos (``block_pairs``, ``_plan_pair``):
   both against the plans from before, at once on two cores (``parallel.Pair``); where their new
   plans collide, the second's colliding vehicles are re-planned.

A pair that one round cuts is locked as it is — the moving vehicle avoids the fixed one, and
neither can make room for the other — so the next partition keeps it inside a block. Every
block starts collision-free and ``solve_scp`` returns a collision-free iterate, so the fleet is
collision-free after every block, and each block's effort only falls. Rounds stop when one
lowers the effort by less than ``ROUND_TOLERANCE``, or after ``MAX_ROUNDS``.

Vehicles close to no one that fly their own optimum are optimal and left out; one close to no
one but off its own optimum (it avoided a vehicle that has since moved away) joins a block.
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np
import scipy.sparse as sp

from groundstation.arrays import FloatArray, IntArray
from groundstation.errors import InfeasibleError
from groundstation.planning import dynamics as dyn
from groundstation.planning.decoupled import (
    _subproblem,
    _subproblem_settings,
    cross_collisions,
    own_trajectories,
    solve_decoupled,
)
from groundstation.planning.graphs import connected_components, normalized_laplacian
from groundstation.planning.iterate import make_iterate, pair_segments
from groundstation.planning.parallel import Pair
from groundstation.planning.problem import (
    FleetTrajectories,
    OnIteration,
    PlanningProblem,
    SCPResult,
    SCPSettings,
    pass_entry,
)
from groundstation.planning.scp import solve_scp

#: The decoupled plan is only the collision-free start, so its subproblems stop at 1 % (the
#: SCP's ``epsilon``): 200 vehicles, seeds 0-2, took 6.6, 7.0, 8.5 s instead of 6.4, 9.1, 8.6 s,
#: and the rounds from it ended 0.5-1.7 % lower (a less converged start commits the vehicles
#: planned late less to their detours)
START_EPSILON = 1e-2
#: Largest block: the joint SCP of up to ~24 vehicles is fast (``planner.AUTO_JOINT_MAX_VEHICLES``).
BLOCK_SIZE = 25
#: Pair-steps within this multiple of R count as coupling for the partition.
COUPLING_FACTOR = 1.2
#: SCP iterations per block and round: the next round goes on where this one stopped.
BLOCK_ITERATIONS = 3
#: Weight, in the next round's partition, of a close pair-step that the last round's blocks cut
#: (a cut pair stays as it is: the vehicle that moves avoids the fixed one and neither can make
#: room for the other, so the pair is put into one block next)
CUT_BOOST = 10.0
#: SCP iterations for the colliding vehicles when two blocks planned at once collide
REPAIR_ITERATIONS = 10
#: Rounds stop once a round lowers the effort by less than this fraction ...
ROUND_TOLERANCE = 0.005
#: ... or after this many rounds.
MAX_ROUNDS = 8


def vehicle_efforts(accelerations_mps2: FloatArray, step_s: float) -> FloatArray:
    """Each vehicle's control effort ``h sum_k ||a_k||^2`` (``dynamics.effort`` per vehicle)."""
    a = np.asarray(accelerations_mps2)
    efforts: FloatArray = np.sum(a * a, axis=(1, 2)) * step_s
    return efforts


def _fiedler_halves(nodes: IntArray, weights: sp.csr_matrix) -> tuple[IntArray, IntArray]:
    """Split the connected ``nodes`` in two equal halves along the Fiedler vector (the
    eigenvector of the second-smallest eigenvalue of the normalised graph Laplacian), which
    approximately minimises the weight of the cut edges relative to the halves' sizes
    (spectral bisection; Fiedler 1973, Shi & Malik 2000)."""
    vec = np.linalg.eigh(normalized_laplacian(weights[nodes][:, nodes].toarray()))[1][:, 1]
    order = np.argsort(vec, kind="stable")
    half = len(nodes) // 2
    return nodes[np.sort(order[:half])], nodes[np.sort(order[half:])]


def coupling_blocks(
    num_vehicles: int,
    i: IntArray,
    j: IntArray,
    block_size: int = BLOCK_SIZE,
    extra: IntArray | None = None,
    weight: FloatArray | None = None,
) -> list[IntArray]:
    """Blocks of at most ``block_size`` vehicles that cut few of the coupling pairs ``(i, j)``
    (one entry per close pair-step: the edge weights).

    The connected components of the coupling graph are bisected recursively
    (``_fiedler_halves``) until no piece exceeds ``block_size``; the pieces are then packed,
    largest first, into blocks of at most ``block_size`` (first fit). Only vehicles with a
    coupling pair, plus ``extra``, are placed; an ``extra`` vehicle without pairs is a piece of one.
    """
    weight = np.ones(len(i)) if weight is None else weight
    w = sp.coo_matrix((weight, (i, j)), shape=(num_vehicles, num_vehicles)).tocsr()
    w = (w + w.T).tocsr()
    placed = np.zeros(num_vehicles, dtype=bool)
    placed[i] = placed[j] = True
    if extra is not None:
        placed[extra] = True
    label = connected_components(num_vehicles, i, j)
    pending = [np.flatnonzero((label == c) & placed) for c in np.unique(label[placed])]
    pieces = []
    while pending:
        nodes = pending.pop()
        if len(nodes) <= block_size:
            pieces.append(nodes)
        else:
            pending.extend(_fiedler_halves(nodes, w))
    blocks: list[list[IntArray]] = []
    sizes: list[int] = []
    for piece in sorted(pieces, key=lambda x: (-len(x), int(x[0]))):
        for b, size in enumerate(sizes):
            if size + len(piece) <= block_size:
                blocks[b].append(piece)
                sizes[b] += len(piece)
                break
        else:
            blocks.append([piece])
            sizes.append(len(piece))
    return [np.sort(np.concatenate(b)) for b in blocks]


def _block_result(
    pb: PlanningProblem, block: IntArray, a: FloatArray, p: FloatArray, v: FloatArray, sub_settings: SCPSettings
) -> SCPResult | None:
    """The joint SCP of ``block`` against everyone else's current plan; None if it finds no safe
    plan (from a collision-free start it always does; from a colliding one it may not)."""
    others = np.setdiff1d(np.arange(pb.num_vehicles), block)
    sub = _subproblem(pb, list(block), list(others), a, p, v)
    try:
        return solve_scp(sub, sub_settings, initial_a=a[block])
    except InfeasibleError:
        return None


def _apply(res: SCPResult | None, block: IntArray, a: FloatArray, p: FloatArray, v: FloatArray) -> int:
    """Write ``block``'s new plan into the fleet's arrays (None: keep the old); the QPs solved."""
    if res is None:
        return 0
    a[block], p[block], v[block] = res.accelerations_mps2, res.positions_m, res.velocities_mps
    return res.qp_solves


def block_labels(blocks: list[IntArray], num_vehicles: int) -> IntArray:
    """Each vehicle's block index (-1: in none)."""
    label = np.full(num_vehicles, -1)
    for b, block in enumerate(blocks):
        label[block] = b
    return label


def block_pairs(
    blocks: list[IntArray], i: IntArray, j: IntArray, num_vehicles: int
) -> list[tuple[IntArray, IntArray | None]]:
    """The blocks in twos, to plan at once: each with the not yet paired block it shares the
    fewest close pair-steps ``(i, j)`` with (taken in list order), the last alone when their
    number is odd."""
    label = block_labels(blocks, num_vehicles)
    coupling = np.zeros((len(blocks), len(blocks)))
    both = (label[i] >= 0) & (label[j] >= 0)
    np.add.at(coupling, (label[i][both], label[j][both]), 1.0)
    coupling += coupling.T
    free = list(range(len(blocks)))
    pairs = []
    while free:
        b = free.pop(0)
        partner = min(free, key=lambda c: (coupling[b, c], c)) if free else None
        if partner is not None:
            free.remove(partner)
        pairs.append((blocks[b], None if partner is None else blocks[partner]))
    return pairs


def _plan_pair(
    pb: PlanningProblem,
    first: IntArray,
    second: IntArray | None,
    a: FloatArray,
    p: FloatArray,
    v: FloatArray,
    sub_settings: SCPSettings,
    pair: Pair,
) -> int:
    """Re-plan the blocks ``first`` and ``second``, in place; returns the QPs solved.

    Both are planned against the plans from before (``pair.run``: at once on two cores). Where
    the two new plans collide, the colliding vehicles of ``second`` are re-planned against
    everyone's new plans (a small SCP from a colliding start); if that finds no safe plan,
    ``second`` is re-planned from its old plan against ``first``'s new one. Every plan written is
    collision-free."""
    if second is None:
        return _apply(_block_result(pb, first, a, p, v, sub_settings), first, a, p, v)
    res_first, res_second = pair.run(
        _block_result, (pb, first, a, p, v, sub_settings), (pb, second, a, p, v, sub_settings)
    )
    old = a[second].copy(), p[second].copy(), v[second].copy()
    solves = _apply(res_first, first, a, p, v) + _apply(res_second, second, a, p, v)
    colliding = second[cross_collisions(pb, (p[first], v[first], a[first]), (p[second], v[second], a[second]))]
    if colliding.size == 0:
        return solves
    repair = _block_result(pb, colliding, a, p, v, replace(sub_settings, max_iterations=REPAIR_ITERATIONS))
    if repair is not None:
        return solves + _apply(repair, colliding, a, p, v)
    a[second], p[second], v[second] = old
    return solves + _apply(_block_result(pb, second, a, p, v, sub_settings), second, a, p, v)


def refine_blocks(
    pb: PlanningProblem,
    start: SCPResult,
    own_effort: FloatArray,
    settings: SCPSettings = SCPSettings(),
    progress: OnIteration | None = None,
    max_rounds: int = MAX_ROUNDS,
    tolerance: float = ROUND_TOLERANCE,
    block_size: int = BLOCK_SIZE,
    workers: int | None = None,
) -> SCPResult:
    """Refine the collision-free plan ``start`` block by block (module docstring).
    ``own_effort``: each vehicle's effort on its own optimum (a vehicle that flies it and is
    close to no one is left out). ``workers``: processes for the pairs of blocks (``parallel.Pair``:
    default two on two cores; the result is the same on one)."""
    with Pair(workers) as pair:
        return _rounds(pb, start, own_effort, settings, progress, max_rounds, tolerance, block_size, pair)


def _rounds(
    pb: PlanningProblem,
    start: SCPResult,
    own_effort: FloatArray,
    settings: SCPSettings,
    progress: OnIteration | None,
    max_rounds: int,
    tolerance: float,
    block_size: int,
    pair: Pair,
) -> SCPResult:
    """``refine_blocks``'s rounds, the blocks in twos (``block_pairs``, ``_plan_pair``)."""
    t0 = time.perf_counter()
    p, v, a = (x.copy() for x in (start.positions_m, start.velocities_mps, start.accelerations_mps2))
    sub_settings = _subproblem_settings(settings, BLOCK_ITERATIONS)
    history, qp_solves = list(start.iterations), start.qp_solves
    effort = dyn.effort(a, pb.step_s)
    last_label: IntArray | None = None
    for rnd in range(1, max_rounds + 1):
        before = effort
        i, j = pair_segments(pb, p, v, a, COUPLING_FACTOR * pb.radius_m)[:2]
        off_optimum = np.flatnonzero(vehicle_efforts(a, pb.step_s) > own_effort * (1 + 1e-6) + 1e-9)
        weight = np.ones(len(i))
        if last_label is not None:
            weight[last_label[i] != last_label[j]] = CUT_BOOST
        blocks = coupling_blocks(pb.num_vehicles, i, j, block_size, off_optimum, weight)
        last_label = block_labels(blocks, pb.num_vehicles)
        if rnd % 2 == 0:
            blocks = blocks[::-1]  # alternate the order: no block always moves last
        for first, second in block_pairs(blocks, i, j, pb.num_vehicles):
            qp_solves += _plan_pair(pb, first, second, a, p, v, sub_settings, pair)
        effort = dyn.effort(a, pb.step_s)
        entry = pass_entry(len(history), effort, 0.0, time.perf_counter() - t0, stage="blocks", blocks=len(blocks))
        history.append(entry)
        if progress is not None:
            progress(entry)
        if before - effort < tolerance * effort:
            break
    it = make_iterate(pb, p, v, a)
    if it.max_violation_m > 0.0:  # never expected: every block stays clear of everyone
        raise InfeasibleError(f"block refinement left a collision ({it.worst})")
    return SCPResult(
        a,
        p,
        v,
        history,
        converged=True,
        solve_time_s=start.solve_time_s + time.perf_counter() - t0,
        qp_solves=qp_solves,
    )


def solve_blocks(
    pb: PlanningProblem,
    settings: SCPSettings = SCPSettings(),
    progress: OnIteration | None = None,
    optima: FleetTrajectories | None = None,
    workers: int | None = None,
    max_rounds: int = MAX_ROUNDS,
    tolerance: float = ROUND_TOLERANCE,
    block_size: int = BLOCK_SIZE,
) -> SCPResult:
    """The decoupled plan (``solve_decoupled``), refined block by block (``refine_blocks``, with
    ``max_rounds``, ``tolerance`` and ``block_size``); ``workers``: processes for both
    (``parallel.Pair``)."""
    optima = own_trajectories(pb, settings) if optima is None else optima
    start = solve_decoupled(
        pb, replace(settings, epsilon=START_EPSILON), progress=progress, optima=optima, workers=workers
    )
    return refine_blocks(
        pb,
        start,
        vehicle_efforts(optima[2], pb.step_s),
        settings,
        progress,
        max_rounds=max_rounds,
        tolerance=tolerance,
        block_size=block_size,
        workers=workers,
    )
