"""Experiment: the batched lockstep RK4 kernel, B samples integrated together (not used by
the generator, which runs `datagen.integrator.integrate_rk4` one sample per call).

Measured 0.72-0.90x the one-sample kernel's rate on compound faults
(docs/results/kernel-history.md, "Batched lockstep kernel"; `generate.lockstep` of
bench/generate.py times it), so it stays an
experiment beside the benchmarks. Its check against the one-sample kernel is
bench/test_batch_kernel.py (`python -m pytest bench/test_batch_kernel.py`, from the repository
root). It is built from the one-sample kernel's own pieces (datagen.model's equations and
datagen.integrator's step helpers), so the two integrate the same equations.
"""

from __future__ import annotations

import math

import numpy as np

from datagen._jit import kernel
from datagen.integrator import _RESYNC, _half_turns, _increment, _small_turn, _spin
from datagen.model import (
    A_CAGE,
    A_SHAFT,
    A_SPIN,
    COS_HALF_WIDTH,
    DEFECT_FIELDS,
    KIND,
    OUTER_CODE,
    P_CC,
    P_CP,
    P_CR,
    P_CS,
    P_INV_MP,
    P_INV_MS,
    P_K,
    P_KP,
    P_KS,
    P_MISALIGN_C,
    P_MISALIGN_S,
    P_UNBALANCE_C,
    P_UNBALANCE_S,
    P_W,
    P_XS0,
    P_YS0,
    accelerations,
    ball_deflection,
    ball_load,
    exact_angles,
    excitation,
    place_defect,
    rotate,
    shaft_forces,
)


@kernel
def integrate_rk4_batch(y0, p, defects, strikes, pitch_cos, pitch_sin, tracks, dt, n_steps):
    """`integrate_rk4` for a batch of B samples in lockstep; returns the pedestal accelerations
    [B, 2, n_steps] (m/s^2) and each sample's first non-finite step [B] (-1 if none; the
    other samples go on).

    The samples share the ball count (pitch_cos/sin [Z]), dt and n_steps; each has its own
    column of y0 [8, B] and p [N_PARAMETERS, B] and its own block of the defect table
    [B, n_defects, DEFECT_FIELDS], strikes [B, n_defects, n_revolutions] and angle tracks
    [B, 2 n_steps + 1, 3] ([B, 0, 3]: all steady), padded to the longest by `stack_samples`.
    The state is held as structure of arrays, sample index last, so that the loops over the
    balls, angles and states run across the samples in the vector lanes; the defect lookup of
    the loaded balls runs sample by sample. The equations are the one-sample kernel's (the
    model.py functions); the results agree with it to rounding (about 1e-13 of the peak: the
    compiler fuses multiply-adds differently in the two loop structures), and a sample's
    result does not depend, to the bit, on the batch it is in (bench/test_batch_kernel.py)."""
    n = 8
    n_samples, n_balls = y0.shape[1], pitch_cos.shape[0]
    accel = np.empty((n_steps, 2, n_samples))  # transposed on return
    bad = np.full(n_samples, -1)
    y = y0.copy()
    k1 = np.empty((n, n_samples))
    k2 = np.empty((n, n_samples))
    k3 = np.empty((n, n_samples))
    k4 = np.empty((n, n_samples))
    stage = np.empty((n, n_samples))
    ball_cos = np.empty((n_balls, n_samples))
    ball_sin = np.empty((n_balls, n_samples))
    deflection = np.empty((n_balls, n_samples))
    forces = np.empty((2, n_samples))
    phases = np.empty((n_samples, defects.shape[1], 3))
    angles = np.empty((3, 2, n_samples))
    one = np.empty((3, 2))
    half = 0.5 * dt
    steady = tracks.shape[1] == 0
    half_turn = np.empty((3, 2, n_samples))
    for b in range(n_samples):
        _half_turns(p[:, b], half, one)
        half_turn[:, :, b] = one
    for i in range(n_steps):
        start = 2 * i
        if (i & _RESYNC) == 0:
            for b in range(n_samples):
                if steady:
                    exact_angles(i * dt, p[:, b], one)
                    angles[:, :, b] = one
                else:
                    for row in range(3):
                        angles[row, 0, b] = math.cos(tracks[b, start, row])
                        angles[row, 1, b] = math.sin(tracks[b, start, row])
                if bad[b] < 0 and not np.all(np.isfinite(y[:, b])):
                    bad[b] = i
            _place_batch(
                angles,
                start,
                p,
                half,
                defects,
                strikes,
                pitch_cos,
                pitch_sin,
                tracks,
                ball_cos,
                ball_sin,
                phases,
            )
        _derivatives_batch(
            y, angles, ball_cos, ball_sin, p, defects, phases, deflection, forces, k1
        )
        _stage_batch(y, half, k1, stage)
        _advance_batch(angles, tracks, start, half_turn)
        _place_batch(
            angles,
            start + 1,
            p,
            half,
            defects,
            strikes,
            pitch_cos,
            pitch_sin,
            tracks,
            ball_cos,
            ball_sin,
            phases,
        )
        _derivatives_batch(
            stage, angles, ball_cos, ball_sin, p, defects, phases, deflection, forces, k2
        )
        _stage_batch(y, half, k2, stage)
        _derivatives_batch(
            stage, angles, ball_cos, ball_sin, p, defects, phases, deflection, forces, k3
        )
        _stage_batch(y, dt, k3, stage)
        _advance_batch(angles, tracks, start + 1, half_turn)
        _place_batch(
            angles,
            start + 2,
            p,
            half,
            defects,
            strikes,
            pitch_cos,
            pitch_sin,
            tracks,
            ball_cos,
            ball_sin,
            phases,
        )
        _derivatives_batch(
            stage, angles, ball_cos, ball_sin, p, defects, phases, deflection, forces, k4
        )
        for b in range(n_samples):
            accel[i, 0, b] = k1[6, b]
            accel[i, 1, b] = k1[7, b]
        for m in range(n):
            for b in range(n_samples):
                y[m, b] += _increment(k1[m, b], k2[m, b], k3[m, b], k4[m, b], dt)
    for b in range(n_samples):
        if bad[b] < 0 and not np.all(np.isfinite(y[:, b])):
            bad[b] = n_steps - 1
    return accel.T, bad


@kernel
def _stage_batch(y, h, k, stage):
    """RK4 stage state y + h k of every sample (columns of [8, B])."""
    for m in range(y.shape[0]):
        for b in range(y.shape[1]):
            stage[m, b] = y[m, b] + h * k[m, b]


@kernel
def _advance_batch(angles, tracks, k, half_turn):
    """`_advance` of every sample's angles [3, 2, B] from half step k to k + 1."""
    for row in range(3):
        for b in range(angles.shape[2]):
            if tracks.shape[1] == 0:
                dc, ds = half_turn[row, 0, b], half_turn[row, 1, b]
            else:
                dc, ds = _small_turn(tracks[b, k + 1, row] - tracks[b, k, row])
            angles[row, 0, b], angles[row, 1, b] = rotate(
                angles[row, 0, b], angles[row, 1, b], dc, ds
            )


@kernel
def _place_batch(
    angles, k, p, half, defects, strikes, pitch_cos, pitch_sin, tracks, ball_cos, ball_sin, phases
):
    """`model.place_elements` of every sample of a batch at half step k (integrate_rk4_batch's
    layout): the balls across the samples, the defects sample by sample."""
    n_samples = angles.shape[2]
    for j in range(pitch_cos.shape[0]):
        for b in range(n_samples):
            ball_cos[j, b], ball_sin[j, b] = rotate(
                angles[A_CAGE, 0, b], angles[A_CAGE, 1, b], pitch_cos[j], pitch_sin[j]
            )
    if defects.shape[1] == 0:
        return
    for b in range(n_samples):
        spin_angle = _spin(tracks[b], p[:, b], k, half)
        for row in range(defects.shape[1]):
            place_defect(
                row,
                angles[A_SHAFT, 0, b],
                angles[A_SHAFT, 1, b],
                angles[A_SPIN, 0, b],
                angles[A_SPIN, 1, b],
                spin_angle,
                defects[b],
                strikes[b],
                phases[b],
            )


@kernel
def _derivatives_batch(y, angles, ball_cos, ball_sin, p, defects, phases, deflection, forces, out):
    """`model.derivatives` of every sample (column) of the batch state y [8, B] into `out`
    [8, B]: each ball's deflection and load across the samples (vector lanes), the defect
    excitation of the loaded balls sample by sample, then the state rates; work arrays
    `deflection` [Z, B] and `forces` [2, B]."""
    n_samples, n_balls = y.shape[1], ball_cos.shape[0]
    for j in range(n_balls):
        for b in range(n_samples):
            deflection[j, b] = ball_deflection(
                y[0, b] - y[2, b], y[1, b] - y[3, b], ball_cos[j, b], ball_sin[j, b], p[P_CR, b]
            )
    if defects.shape[1] > 0:
        for b in range(n_samples):
            for j in range(n_balls):
                if deflection[j, b] > 0.0:
                    deflection[j, b] -= excitation(
                        j, ball_cos[j, b], ball_sin[j, b], defects[b], phases[b]
                    )
    for b in range(n_samples):
        forces[0, b] = 0.0
        forces[1, b] = 0.0
    for j in range(n_balls):
        for b in range(n_samples):
            c, s = ball_cos[j, b], ball_sin[j, b]
            normal_velocity = (y[4, b] - y[6, b]) * c + (y[5, b] - y[7, b]) * s
            q = ball_load(deflection[j, b], p[P_K, b], p[P_CC, b], normal_velocity)
            forces[0, b] += q * c
            forces[1, b] += q * s
    for m in range(4):
        for b in range(n_samples):
            out[m, b] = y[m + 4, b]
    # One loop per acceleration, each keeping only the inputs it needs, so that every loop
    # stays within the vectorizer's limit on run-time checks of overlapping arrays.
    for b in range(n_samples):
        out[4, b] = _accelerations_of(y, forces, angles, p, b)[0]
    for b in range(n_samples):
        out[5, b] = _accelerations_of(y, forces, angles, p, b)[1]
    for b in range(n_samples):
        out[6, b] = _accelerations_of(y, forces, angles, p, b)[2]
    for b in range(n_samples):
        out[7, b] = _accelerations_of(y, forces, angles, p, b)[3]


@kernel
def _accelerations_of(y, forces, angles, p, b):
    """`model.accelerations` of sample b of a batch (integrate_rk4_batch's layout)."""
    ux, uy = shaft_forces(
        angles[A_SHAFT, 0, b],
        angles[A_SHAFT, 1, b],
        p[P_UNBALANCE_C, b],
        p[P_UNBALANCE_S, b],
        p[P_MISALIGN_C, b],
        p[P_MISALIGN_S, b],
    )
    return accelerations(
        y[0, b],
        y[1, b],
        y[2, b],
        y[3, b],
        y[4, b],
        y[5, b],
        y[6, b],
        y[7, b],
        forces[0, b],
        forces[1, b],
        ux,
        uy,
        p[P_W, b],
        p[P_INV_MS, b],
        p[P_INV_MP, b],
        p[P_KS, b],
        p[P_KP, b],
        p[P_CS, b],
        p[P_CP, b],
        p[P_XS0, b],
        p[P_YS0, b],
    )


def stack_samples(samples):
    """The batch inputs of `integrate_rk4_batch` from the `integrate_rk4` inputs of each sample.

    Parameters
    ----------
    samples : sequence of tuple
        Per sample (y0, p, defects, strikes, pitch_cos, pitch_sin, track), as `simulate` passes
        them to `integrate_rk4`; all with the same ball count and either all steady (empty
        track) or all with tracks of the same length.

    Returns
    -------
    tuple
        (y0 [8, B], p [N_PARAMETERS, B], defects, strikes, pitch_cos, pitch_sin, tracks). The
        defect tables are padded to the most defects with rows no ball ever enters (an outer
        race spall of cos(half width) 2), the strike tables to the most revolutions with their
        last column (which the kernel uses beyond the end), so a sample integrates to the
        same bits in any batch.
    """
    y0, p, tables, strike_tables, pitch_cos, pitch_sin, tracks = zip(*samples, strict=True)
    if any(not np.array_equal(pitch, pitch_cos[0]) for pitch in pitch_cos):
        raise ValueError("the samples of a batch must share the ball count")
    if len({track.shape for track in tracks}) > 1:
        raise ValueError("the samples of a batch must all be steady or share the track length")
    n_defects = max(table.shape[0] for table in tables)
    n_revolutions = max(table.shape[1] for table in strike_tables)
    defects = np.zeros((len(samples), n_defects, DEFECT_FIELDS))
    defects[:, :, KIND] = OUTER_CODE
    defects[:, :, COS_HALF_WIDTH] = 2.0
    strikes = np.ones((len(samples), n_defects, n_revolutions))
    for b, (table, struck) in enumerate(zip(tables, strike_tables, strict=True)):
        defects[b, : table.shape[0]] = table
        strikes[b, : struck.shape[0]] = np.pad(
            struck, ((0, 0), (0, n_revolutions - struck.shape[1])), mode="edge"
        )
    return (
        np.stack(y0, axis=1),
        np.stack(p, axis=1),
        defects,
        strikes,
        pitch_cos[0],
        pitch_sin[0],
        np.stack(tracks),
    )
