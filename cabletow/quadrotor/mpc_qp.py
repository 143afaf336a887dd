"""The QP of the quadrotor MPC, problem (10): variables, rows, sparsity and per-solve index maps.

x_0 is the measured error state, so it is no decision variable: z = col{x_1..x_N, du_0..du_{N-1},
s_sep, s_obs} and the rows are, in this order,

    (10b)  Ad_k x_k + Bd_k du_k - x_{k+1} = -cd_k   (k = 0: Ad_0 x_init moved to the bound)
    (10e), (10f)  du_min <= du_k <= du_max
    (10c)  n . p_k + s >= r_1 + n . p^quadruped_k,        k = 1..N   (if ``sep``)
    (10d)  n . p_k + s >= r_2 + radius + n . c_obstacle,  k = 1..N   (``n_obs`` slots)
    s >= 0

((10b) carries -I on x_{k+1}, so that Ad, Bd enter A as they are). The cost (10a) is a sum of
weighted squares: P = 2 diag(w) is constant, q = -2 w target, the constant w target^2 (x_0's
stage cost included). The slacks are penalised linearly (exact penalty) and quadratically, so
the QP is always feasible.

Rows of (10c) without a quadruped trajectory and of empty obstacle slots would be vacuous
(l = -inf) but still cost OSQP work in every iteration, so there is one :class:`QpLayout` per
(``sep``, ``n_obs``), each with its sparsity pattern (the structurally nonzero entries of Ad, Bd
only: ``AD_PATTERN``, ``BD_PATTERN``), its OSQP instance and preallocated q, l, u and A values,
which a solve writes through index maps precomputed here (no per-stage loops, no sparse matrix
construction). Warm starts pass from one layout to another through the full one (every row and
slack), resampled along the horizon by :class:`KnotShift`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import osqp
import scipy.sparse as sp

from cabletow.quadrotor.mpc_model import AD_PATTERN, BD_PATTERN, BIG, NU, NX, LinearisedProblem

_AD_ROWS, _AD_COLS = np.nonzero(AD_PATTERN)
_BD_ROWS, _BD_COLS = np.nonzero(BD_PATTERN)


@dataclass(frozen=True)
class CostWeights:
    """The weights of (10a) as the QP uses them (P entries are 2 w)."""

    w_state0: np.ndarray   # (9,) the stage weight of x_0 [p, dv, dR]
    w_pos: np.ndarray      # (N+1, 3) position tracking weight per knot, the terminal one scaled
    P_state: np.ndarray    # (9 (N+1),) 2 w of x_0..x_N, the formation weight added for k < N
    P_input: np.ndarray    # (4 N,) 2 w of du_0..du_{N-1}
    P_slack: float         # 2 w of each slack
    slack_lin: float       # linear slack penalty
    w_formation: float     # L_p^q of (10a)

    def stage0(self, x0: np.ndarray, lin: LinearisedProblem) -> float:
        """The k = 0 terms of (10a) at x_0 = ``x0``."""
        e = x0.copy()
        e[0:3] -= lin.p_ref[0]
        f = x0[0:3] - lin.form_target[0]
        return float(np.vdot(self.w_state0 * e, e) + self.w_formation * np.vdot(f, f))


class KnotShift:
    """Resamples a vector of knot blocks (z or y, blocks laid out knot after knot) some knots
    later, for the warm start of a solve whose reference starts later: for every entry its knot
    index k, its block's knot count K and stride, and base (the entry's index at knot 0)."""

    def __init__(self, spec: list[tuple[int, int]]) -> None:
        kk, KK, st = [], [], []
        for K, width in spec:
            kk.append(np.repeat(np.arange(K), width)); KK.append(np.full(K * width, K))
            st.append(np.full(K * width, width))
        self.k, self.K, self.stride = np.concatenate(kk), np.concatenate(KK), np.concatenate(st)
        self.base = np.arange(self.k.size) - self.k * self.stride
        self._idx: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    def restricted(self, entries: np.ndarray) -> KnotShift:
        """The same maps for the sub-vector ``entries`` (indices into this vector)."""
        out = object.__new__(KnotShift)
        out.k, out.K = self.k[entries], self.K[entries]
        out.stride, out.base = self.stride[entries], self.base[entries]
        out._idx = {}
        return out

    def __call__(self, v: np.ndarray, shift: float) -> np.ndarray:
        """``v`` resampled ``shift`` knots later: linear interpolation between knots, the last
        knot held. The gather indices depend only on the whole part of ``shift`` and are kept
        (the MPC runs at a fixed fraction of dt, so it is the same one every solve)."""
        i = int(shift)
        idx = self._idx.get(i)
        if idx is None:
            k0 = np.minimum(self.k + i, self.K - 1)
            k1 = np.minimum(k0 + 1, self.K - 1)
            idx = self._idx[i] = (self.base + k0 * self.stride, self.base + k1 * self.stride)
        a = shift - i
        out = v[idx[0]]
        out *= 1.0 - a
        out += a * v[idx[1]]
        return out


def full_layout_shifts(N: int, M: int) -> tuple[KnotShift, KnotShift]:
    """:class:`KnotShift` of z and of y in the layout with every row and slack (``M`` obstacle
    slots): z = [x, du, s_sep, s_obs], y = [(10b), (10e/f), (10c), (10d), s_sep >= 0, s_obs >= 0]."""
    blocks_z = [(N, NX), (N, NU), (N, 1), (N, M)]
    blocks_y = [(N, NX), (N, NU), (N, 1), (N, M), (N, 1), (N, M)]
    return (KnotShift([b for b in blocks_z if b[1] > 0]), KnotShift([b for b in blocks_y if b[1] > 0]))


class _Entries:
    """Entries of A in the order added: rows, columns, values (nan where written every solve)."""

    def __init__(self) -> None:
        self.rows: list[np.ndarray] = []
        self.cols: list[np.ndarray] = []
        self.vals: list[np.ndarray] = []
        self.n = 0

    def add(self, r: object, c: object, value: float = np.nan) -> np.ndarray:
        """Appends entries (r, c); returns their indices in the order added."""
        e0 = self.n
        self.n += np.size(r)
        self.rows.append(np.asarray(r)); self.cols.append(np.asarray(c)); self.vals.append(np.full(np.size(r), value))
        return np.arange(e0, self.n)


class QpLayout:
    """One layout of the QP of (10) (module docstring), with its OSQP instance and preallocated
    data. ``z_full``, ``y_full`` place this layout's entries in the one with every row and slack
    (sep, n_obs = max_obstacles), through which warm starts pass from one layout to another."""

    def __init__(self, N: int, M: int, sep: bool, n_obs: int, weights: CostWeights,
                 shift_z_full: KnotShift, shift_y_full: KnotShift) -> None:
        self.N, self.sep, self.n_obs, self.weights = N, sep, n_obs, weights
        n_sep = N if sep else 0
        self.nx, self.nu, self.ns = NX * N, NU * N, n_sep + N * n_obs
        self.nz = self.nx + self.nu + self.ns
        entries = _Entries()
        e_Ad, e_Bd = self._dynamics_rows(entries)
        e_sep, e_obs = self._inequality_rows(entries, n_sep)
        self._index_maps(entries, e_Ad, e_Bd, e_sep, e_obs)
        self._cost_and_bounds()
        self._warm_start_maps(M, n_sep, shift_z_full, shift_y_full)
        self.solver: osqp.OSQP | None = None
        self.Ax_sent: np.ndarray | None = None  # constraint values OSQP holds

    def _dynamics_rows(self, entries: _Entries) -> tuple[list[np.ndarray], list[np.ndarray]]:
        """(10b), rows 9k..9k+8: -x_{k+1}, Ad_k x_k (k > 0), Bd_k du_k; returns the entries of
        Ad, Bd."""
        iu0 = self.nx
        e_Ad, e_Bd = [], []
        for k in range(self.N):
            r0 = NX * k
            entries.add(r0 + np.arange(NX), NX * k + np.arange(NX), -1.0)        # -x_{k+1}
            if k > 0:
                e_Ad.append(entries.add(r0 + _AD_ROWS, NX * (k - 1) + _AD_COLS))  # Ad_k x_k
            e_Bd.append(entries.add(r0 + _BD_ROWS, iu0 + NU * k + _BD_COLS))     # Bd_k du_k
        return e_Ad, e_Bd

    def _inequality_rows(self, entries: _Entries, n_sep: int) -> tuple[list[np.ndarray], list[np.ndarray]]:
        """(10e), (10f), (10c), (10d), s >= 0 (first rows ``inp_row0``...``slk_row0``, count
        ``nc``); returns the entries of the normals of (10c), (10d)."""
        N, n_obs = self.N, self.n_obs
        iu0, is0 = self.nx, self.nx + self.nu
        e_sep, e_obs = [], []
        self.inp_row0 = r = NX * N
        entries.add(r + np.arange(NU * N), iu0 + np.arange(NU * N), 1.0)    # (10e), (10f)
        self.sep_row0 = r = r + NU * N
        for k in range(n_sep):                                              # (10c): n . p_{k+1} + s
            e_sep.append(entries.add(np.full(3, r + k), NX * k + np.arange(3)))
            entries.add([r + k], [is0 + k], 1.0)
        self.obs_row0 = r = r + n_sep
        for k in range(N):                                                  # (10d), slot j
            for j in range(n_obs):
                e_obs.append(entries.add(np.full(3, r + k * n_obs + j), NX * k + np.arange(3)))
                entries.add([r + k * n_obs + j], [is0 + n_sep + k * n_obs + j], 1.0)
        self.slk_row0 = r = r + N * n_obs
        entries.add(r + np.arange(self.ns), is0 + np.arange(self.ns), 1.0)  # s >= 0
        self.nc = r + self.ns
        return e_sep, e_obs

    def _index_maps(self, entries: _Entries, e_Ad: list[np.ndarray], e_Bd: list[np.ndarray],
                    e_sep: list[np.ndarray], e_obs: list[np.ndarray]) -> None:
        """The CSC pattern of A, its constant values, and where each solve's values go."""
        N = self.N
        rr, cc, vv = np.concatenate(entries.rows), np.concatenate(entries.cols), np.concatenate(entries.vals)
        marker = sp.csc_matrix((np.arange(1, rr.size + 1, dtype=float), (rr, cc)), shape=(self.nc, self.nz))
        marker.sort_indices()
        if marker.nnz != rr.size:
            raise RuntimeError("duplicate entries in the constraint pattern")
        perm = marker.data.astype(np.int64) - 1          # CSC slot j holds entry perm[j]
        pos = np.empty(rr.size, dtype=np.int64)
        pos[perm] = np.arange(rr.size)                   # entry e sits in CSC slot pos[e]
        self.A_pattern = marker
        self.Ax = np.nan_to_num(vv[perm])                # CSC values; the per-solve ones follow
        none = np.zeros(0, dtype=np.int64)
        cat = lambda xs: np.concatenate(xs) if xs else none  # noqa: E731
        self.ia_Ad, self.ia_Bd = pos[cat(e_Ad)], pos[cat(e_Bd)]
        self.ia_sep, self.ia_obs = pos[cat(e_sep)], pos[cat(e_obs)]
        # ... taken from Ad.ravel(), Bd.ravel() at these indices (knots 1..N-1 of Ad, all of Bd)
        self.src_Ad = (np.arange(1, N)[:, None] * (NX * NX) + _AD_ROWS * NX + _AD_COLS).ravel()
        self.src_Bd = (np.arange(N)[:, None] * (NX * NU) + _BD_ROWS * NU + _BD_COLS).ravel()

    def _cost_and_bounds(self) -> None:
        """P (constant), q and l, u with their constant entries, and views of the parts written
        every solve."""
        N, n_obs, w = self.N, self.n_obs, self.weights
        self.w_pos = w.w_pos[1:]
        self.P_diag = np.r_[w.P_state[NX:], w.P_input, np.full(self.ns, w.P_slack)]
        self.P = sp.diags(self.P_diag, format="csc")
        self.q = np.zeros(self.nz)
        self.q[self.nx + self.nu:] = w.slack_lin                   # linear slack penalty
        self.lo = np.zeros(self.nc)
        self.hi = np.zeros(self.nc)
        self.hi[self.sep_row0:] = BIG                              # (10c), (10d), s >= 0: one-sided
        self.q_p = self.q[:self.nx].reshape(N, NX)[:, 0:3]
        self.dyn_lo, self.dyn_hi = self.lo[:NX * N].reshape(N, NX), self.hi[:NX * N].reshape(N, NX)
        self.inp_lo = self.lo[self.inp_row0:self.sep_row0].reshape(N, NU)
        self.inp_hi = self.hi[self.inp_row0:self.sep_row0].reshape(N, NU)
        self.sep_lo = self.lo[self.sep_row0:self.obs_row0]
        self.obs_lo = self.lo[self.obs_row0:self.slk_row0].reshape(N, n_obs)

    def _warm_start_maps(self, M: int, n_sep: int, shift_z_full: KnotShift, shift_y_full: KnotShift) -> None:
        """This layout's place in the full one: slacks / their rows (10c) k then (10d) (k, j),
        there of N * (1 + M)."""
        N = self.N
        s_obs = N + np.arange(N)[:, None] * M + np.arange(self.n_obs)
        s_full = np.r_[np.arange(n_sep), s_obs.ravel()].astype(np.int64)
        n_xu = self.nx + self.nu
        self.z_full = np.r_[np.arange(n_xu), n_xu + s_full]
        self.y_full = np.r_[np.arange(n_xu), n_xu + s_full, n_xu + N * (1 + M) + s_full]
        self.shift_z = shift_z_full.restricted(self.z_full)
        self.shift_y = shift_y_full.restricted(self.y_full)

    def fill(self, lin: LinearisedProblem) -> float:
        """Write this instance's q, l, u and the A values; returns the constant of (10a)."""
        N = self.N
        # (10a), k = 1..N: w |p - target|^2 = w p^2 - 2 w target . p + w target^2 (the
        # formation term for k < N only)
        tgt_w = self.w_pos * lin.p_ref[1:]
        form = lin.form_target[1:]
        form_w = self.weights.w_formation * form
        const = float(np.vdot(tgt_w, lin.p_ref[1:]) + np.vdot(form_w, form))
        tgt_w[:N - 1] += form_w
        np.multiply(tgt_w, -2.0, out=self.q_p)
        const += self.weights.stage0(lin.x_init, lin)              # x_0 = x_init is fixed
        # (10b): -cd_k, and -(cd_0 + Ad_0 x_init) for k = 0
        np.negative(lin.cd, out=self.dyn_lo)
        self.dyn_lo[0] -= lin.Ad[0] @ lin.x_init
        self.dyn_hi[:] = self.dyn_lo
        self.inp_lo[:] = lin.du_lo
        self.inp_hi[:] = lin.du_hi
        Ax = self.Ax
        Ax[self.ia_Ad] = lin.Ad.reshape(-1)[self.src_Ad]
        Ax[self.ia_Bd] = lin.Bd.reshape(-1)[self.src_Bd]
        if self.sep:
            self.sep_lo[:] = lin.sep_rhs
            Ax[self.ia_sep] = lin.sep_n.reshape(-1)
        if self.n_obs:
            self.obs_lo[:] = lin.obs_rhs[:, :self.n_obs]
            Ax[self.ia_obs] = lin.obs_n[:, :self.n_obs].reshape(-1)
        return const
