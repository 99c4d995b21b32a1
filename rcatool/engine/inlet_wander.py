"""The slow wander of unlogged inlet temperatures, marginalised out of a calibration's fit.

A calibration (:mod:`rcatool.engine.calibrate`) fits each unlogged inlet
temperature as a constant. Real inlets wander by tenths of a kelvin over
minutes; a constant cannot follow that, and the least-squares fit then pushes
whatever parameter best mimics the wander off its true value (measured on
30-minute closed-loop logs with a 0.3 K wander: the process valve's dead band
fitted at 1.4-2.6 % of travel for a true 0.5-0.7 %, hA 10-26 % off; the same
logs without the wander gave the band to 0.01 %).

The wander is the same nuisance the diagnosis's decision rule takes out
(:mod:`rcatool.diagnosis.nuisance`): piecewise linear in time on knots at
most INLET_KNOT_S apart, an Ornstein-Uhlenbeck process of 1-sigma
INLET_WANDER_K and correlation time INLET_WANDER_S about the fitted constant.
The readings are linear in the inlet temperatures (eq. 11 with the flows
given by the valves), so over a knot's hat ``h_j(t)`` the response to the
wander is, quasi-statically (the wander is minutes slow, the process seconds),
``s(t) h_j(t)``, ``s`` the readings' response to a +1 K constant offset of that
inlet. With ``B`` those columns whitened and noise-normalised like the
residual, ``P`` the wander's prior and ``M = B L`` (``L L' = P``), the fit
minimises

    J(theta) = min_nu ||r(theta) - B nu||^2 + nu' P^-1 nu = ||(I + M M')^(-1/2) r(theta)||^2

(Woodbury; :class:`rcatool.diagnosis.nuisance.NuisanceBasis`): the wander's
likelihood integrated out, so no constant is bent to follow it, and the
parameters' uncertainties include it. The wander is taken as independent
between stretches of at most WANDER_BLOCK_S (its correlation time is a
quarter of that), which keeps every factor small on hours of data.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rcatool.diagnosis.nuisance import (INLET_WANDER_K, INLET_WANDER_S, NuisanceBasis,
                                        inlet_covariance, inlet_hats)
from rcatool.signal.noise import whitened

__all__ = ["InletWander", "WANDER_BLOCK_S"]

#: Longest stretch whose wander is taken out jointly [s]; stretches are independent.
WANDER_BLOCK_S = 1200.0


@dataclass(frozen=True)
class _Block:
    rows: np.ndarray        # indices into the residual vector (fluid 0's rows, then fluid 1's)
    basis: NuisanceBasis    # factor of (I + M M')^(-1/2) over those rows
    M: np.ndarray           # whitened, noise-normalised columns times L
    SL: np.ndarray          # raw columns [K] times L: the wander's effect on the readings
    window: int
    a: int                  # first sample of the block in its window
    b: int                  # one past its last


class InletWander:
    """The wander nuisance of one calibration problem (module doc).

    Build with :meth:`build`; :meth:`apply` maps the whitened, noise-normalised
    residual vector (windows one after the other, each fluid 0's samples then
    fluid 1's) to the one whose squared norm is ``J``; :meth:`estimate` gives
    the wander's most likely effect on the raw readings.
    """

    def __init__(self, blocks: list[_Block], sizes: list[int]):
        self.blocks = blocks
        self.sizes = sizes

    @classmethod
    def build(cls, responses: list[np.ndarray | None], valid: list[np.ndarray],
              dts: list[float], phi: list[np.ndarray], sigma: np.ndarray) -> "InletWander":
        """``responses[w]``: (n, 2, k) readings' response [K/K] of window w to a +1 K constant
        offset of each of its k unlogged inlets (None: all logged); ``valid[w]`` (n, 2)
        the samples the residual counts; ``phi``, ``sigma`` each fluid's AR whitening
        model and innovation std [K]."""
        blocks: list[_Block] = []
        sizes = [v.shape[0] for v in valid]
        off = 0
        for wi, (s, ok, dt) in enumerate(zip(responses, valid, dts)):
            n = ok.shape[0]
            # a window shorter than the wander's correlation time holds no wander the fitted
            # inlet constant does not already take (it would only blur hA and Cv)
            if s is not None and s.shape[2] and n * dt >= INLET_WANDER_S:
                nb = max(1, int(np.ceil(n * dt / WANDER_BLOCK_S)))
                edges = np.linspace(0, n, nb + 1).round().astype(int)
                for a, b in zip(edges[:-1], edges[1:]):
                    blk = _block(s, ok, dt, a, b, phi, sigma, off, wi)
                    if blk is not None:
                        blocks.append(blk)
            off += 2 * n
        return cls(blocks, sizes)

    def apply(self, v: np.ndarray) -> np.ndarray:
        """``(I + M M')^(-1/2) v`` blockwise (a new vector)."""
        if not self.blocks:
            return v
        v = v.copy()
        for blk in self.blocks:
            v[blk.rows] = blk.basis.taken_out(v[blk.rows])
        return v

    def estimate(self, v: np.ndarray) -> list[np.ndarray]:
        """Per window (n, 2): the wander's most likely effect on the readings [K] given the
        whitened residual vector ``v`` (the posterior mean ``S L (M'M + I)^-1 M' v``)."""
        out = [np.zeros((n, 2)) for n in self.sizes]
        for blk in self.blocks:
            M = blk.M
            u = np.linalg.solve(M.T @ M + np.eye(M.shape[1]), M.T @ v[blk.rows])
            eff = blk.SL @ u
            m = blk.b - blk.a
            out[blk.window][blk.a:blk.b, 0] += eff[:m]
            out[blk.window][blk.a:blk.b, 1] += eff[m:]
        return out


def _block(s, ok, dt, a, b, phi, sigma, off, wi) -> _Block | None:
    """The columns of samples [a, b) of one window (rows ``off`` + fluid * n + i)."""
    n = ok.shape[0]
    m = b - a
    hats = inlet_hats(m, dt)
    k = s.shape[2]
    L1 = np.linalg.cholesky(inlet_covariance(len(hats), (m - 1) * dt, 0.0, INLET_WANDER_K)
                            + 1e-12 * np.eye(len(hats)))
    q = k * len(hats)
    Bw = np.zeros((2 * m, q))
    Sr = np.zeros((2 * m, q))
    for f in range(2):
        p = phi[f].size
        lo = max(0, a - p)
        for e in range(k):
            for j, h in enumerate(hats):
                col = np.zeros(b - lo)
                col[a - lo:] = s[a:b, f, e] * h
                col[~ok[lo:b, f]] = np.nan
                wc, good = whitened(col, phi[f]) if p else (col, np.isfinite(col))
                c = e * len(hats) + j
                Bw[f * m:(f + 1) * m, c] = np.where(good[a - lo:], wc[a - lo:], 0.0) / sigma[f]
                Sr[f * m:(f + 1) * m, c] = s[a:b, f, e] * h
    L = np.kron(np.eye(k), L1)
    M = Bw @ L
    if not np.any(M):
        return None
    rows = np.concatenate([off + f * n + np.arange(a, b) for f in range(2)])
    return _Block(rows=rows, basis=NuisanceBasis(M), M=M, SL=Sr @ L, window=wi, a=a, b=b)
