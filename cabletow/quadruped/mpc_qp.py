"""The QP of one SQP iteration of problem (9): variables, row blocks, sparsity, cost and scaling.

Variables z = col{x_0..x_N, u_0..u_{N-1}, s} (``s``: slacks of the soft collision constraints),
rows (k = 0..N-1 unless noted)::

    min  sum_k |x_k - x^d_k|^2_Lx + |u_k - u^d_k|^2_Lu + |x_N - x^d_N|^2_LN + w1 s + w2 |s|^2  (9a)
    A. x_0 = x(t)                                                      measured state
    B. x_{k+1} = A_k x_k + B_k u_k + c_k   Euler step of (1), tau_1, tau_2 held       (9b)
    C. R(v + omega x r_i + dr_i/dq v^j) = 0          stance feet do not slide ([24])
                                        = v_sw + k_sw (p_sw - p_foot)   swing feet follow the swing curve
    D. +-f_x - mu f_z <= 0, +-f_y - mu f_z <= 0                        stance legs (9e)
    E. 0 <= f_z <= f_max (stance), f_j = 0 (swing, (9f)), |v^j| <= dq_max
    F. q_min <= q_k <= q_max  (k = 1..N)                               URDF / motor limits
    G. n_k . (p_k - p^q_k)_xy + s >= r_1                    (k = 1..N), soft (9c)
    H. n_ko . (p_k - p_o)_xy + s >= r_2 + radius_o          (k = 1..N), soft (9d)
    I. s >= 0

Friction pyramids act on the body-frame forces as (9e) is written. The sparsity is fixed at
construction (:class:`QpLayout`); a solve writes new values into the entries' slots (vectorised,
through precomputed index arrays into the CSC data) and new bounds. OSQP sees the forces in
units of ``force_scale_n`` (and the force rows divided by it), which evens the scales of z.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import scipy.sparse as sp

from cabletow.quadruped.centroidal import NU, NX, TH, VJ, P, Q, V, W
from cabletow.quadruped.mpc_model import INF

if TYPE_CHECKING:
    from cabletow.quadruped.mpc import QuadrupedMpcParams


@dataclass(frozen=True)
class QpData:
    """The QP of one iteration: min 0.5 z'Pz + q'z + c s.t. l <= Az <= u (for the bench)."""

    p: sp.csc_matrix
    q: np.ndarray
    a: sp.csc_matrix
    l: np.ndarray
    u: np.ndarray
    const: float


class _Pattern:
    """Entries of A (row and column index arrays) in the order added."""

    def __init__(self) -> None:
        self.rows: list[np.ndarray] = []
        self.cols: list[np.ndarray] = []

    @property
    def count(self) -> int:
        """Entries added so far: the slot of the next one in the value vector."""
        return sum(len(r) for r in self.rows)

    def add(self, r: object, c: object) -> None:
        r, c = np.broadcast_arrays(np.asarray(r), np.asarray(c))
        self.rows.append(r.ravel())
        self.cols.append(c.ravel())


class QpLayout:
    """Row blocks A-I (module docstring) for horizon N: where each block's rows (``row_*``) and
    per-solve entries (``slot_*`` into ``vals``, the values in the order added) lie, the CSC
    pattern, the constant cost diagonal and the scaling OSQP sees."""

    def __init__(self, prm: QuadrupedMpcParams) -> None:
        n, n_obs = prm.horizon_n, prm.max_obstacles
        self.n = n
        self.nxv = (n + 1) * NX
        self.nuv = n * NU
        self.ns = n * (1 + n_obs)
        self.nz = self.nxv + self.nuv + self.ns
        pat = _Pattern()
        row = self._state_rows(pat)
        row = self._foot_rows(pat, row)
        row = self._friction_rows(pat, row, prm.friction_mu)
        row = self._box_rows(pat, row)
        self.m = self._collision_rows(pat, row, n_obs)
        rows_a, cols_a = self._csc(pat)
        self._cost(prm)
        self._scaling(prm, rows_a, cols_a)

    # ------------------------------------------------------------------ row blocks
    def _state_rows(self, pat: _Pattern) -> int:
        """A. x_0 = x(t); B. dynamics (9b): x_{k+1} - Ad x_k - Bd u_k = c_k. Returns the next row."""
        n, ks = self.n, np.arange(self.n)
        pat.add(np.arange(NX), np.arange(NX))
        self.row_init = slice(0, NX)
        row = NX
        mask_a = np.eye(NX, dtype=bool)
        for rs, cs in ((TH, TH), (TH, W), (P, TH), (P, V), (W, W), (W, Q), (V, TH), (V, W), (V, V)):
            mask_a[rs, cs] = True
        mask_b = np.zeros((NX, NU), dtype=bool)
        mask_b[W, :12] = True
        mask_b[V, :12] = True
        mask_b[Q, VJ] = np.eye(12, dtype=bool)
        self.ar, self.ac = np.nonzero(mask_a)
        self.br, self.bc = np.nonzero(mask_b)
        r0 = row + ks[:, None] * NX
        pat.add(r0 + np.arange(NX), (ks[:, None] + 1) * NX + np.arange(NX))  # +I on x_{k+1}
        self.slot_dyn_a = pat.count
        pat.add(r0 + self.ar, ks[:, None] * NX + self.ac)
        self.slot_dyn_b = pat.count
        pat.add(r0 + self.br, self.nxv + ks[:, None] * NU + self.bc)
        self.row_dyn = slice(row, row + n * NX)
        return row + n * NX

    def _foot_rows(self, pat: _Pattern, row: int) -> int:
        """C. foot velocities (no slip / swing tracking), 12 rows per knot."""
        n, ks = self.n, np.arange(self.n)
        mask_gx = np.ones((12, NX), dtype=bool)
        mask_gx[:, P] = False
        mask_gu = np.zeros((12, NU), dtype=bool)
        mask_gu[:, VJ] = True
        self.gxr, self.gxc = np.nonzero(mask_gx)
        self.gur, self.guc = np.nonzero(mask_gu)
        r0 = row + ks[:, None] * 12
        self.slot_gx = pat.count
        pat.add(r0 + self.gxr, ks[:, None] * NX + self.gxc)
        self.slot_gu = pat.count
        pat.add(r0 + self.gur, self.nxv + ks[:, None] * NU + self.guc)
        self.row_foot = slice(row, row + n * 12)
        return row + n * 12

    def _friction_rows(self, pat: _Pattern, row: int, mu: float) -> int:
        """D. friction pyramids (9e), 16 rows per knot (constant values)."""
        n, ks = self.n, np.arange(self.n)
        fr, fc, fv = [], [], []
        for leg in range(4):
            for face, (axis, sgn) in enumerate(((0, 1.0), (0, -1.0), (1, 1.0), (1, -1.0))):
                fr += [4 * leg + face] * 2
                fc += [3 * leg + axis, 3 * leg + 2]
                fv += [sgn, -mu]
        fr, fc, fv = np.array(fr), np.array(fc), np.array(fv)
        self._slot_fric = pat.count
        pat.add(row + ks[:, None] * 16 + fr, self.nxv + ks[:, None] * NU + fc)
        self._fric_vals = np.tile(fv, n)
        self.row_fric = slice(row, row + n * 16)
        return row + n * 16

    def _box_rows(self, pat: _Pattern, row: int) -> int:
        """E. input box: forces (9f / f_z range) and joint velocities; F. joint position box,
        knots 1..N."""
        n, ks = self.n, np.arange(self.n)
        pat.add(row + np.arange(self.nuv), self.nxv + np.arange(self.nuv))
        self.row_ubox = slice(row, row + self.nuv)
        row += self.nuv
        qcols = (ks[:, None] + 1) * NX + 12 + np.arange(12)
        pat.add(row + np.arange(n * 12), qcols.ravel())
        self.row_qbox = slice(row, row + n * 12)
        return row + n * 12

    def _collision_rows(self, pat: _Pattern, row: int, n_obs: int) -> int:
        """G, H. separation (9c) and obstacles (9d), knots 1..N, one slack per row; I. slacks
        >= 0. Returns the number of rows."""
        n, ks = self.n, np.arange(self.n)
        n_coll = n * (1 + n_obs)
        kk = np.repeat(ks + 1, 1 + n_obs)
        self.slot_coll = pat.count
        pat.add(row + np.arange(n_coll)[:, None], np.stack(
            [kk * NX + 3, kk * NX + 4, self.nxv + self.nuv + np.arange(n_coll)], axis=1))
        self.row_coll = slice(row, row + n_coll)
        row += n_coll
        pat.add(row + np.arange(self.ns), self.nxv + self.nuv + np.arange(self.ns))
        self.row_slack = slice(row, row + self.ns)
        return row + self.ns

    # ------------------------------------------------------------------ matrices
    def _csc(self, pat: _Pattern) -> tuple[np.ndarray, np.ndarray]:
        """The CSC pattern and the value vector (constant entries 1 unless set here)."""
        rows_a = np.concatenate(pat.rows)
        cols_a = np.concatenate(pat.cols)
        self.nnz = rows_a.size
        pattern = sp.coo_matrix(
            (np.arange(1, self.nnz + 1, dtype=float), (rows_a, cols_a)), shape=(self.m, self.nz)
        ).tocsc()
        if pattern.nnz != self.nnz:
            raise AssertionError("duplicate entries in the QP pattern")
        self.perm = (pattern.data - 1).astype(np.int64)  # CSC slot j holds entry perm[j]
        self.a_indices, self.a_indptr = pattern.indices.copy(), pattern.indptr.copy()
        self.vals = np.ones(self.nnz)  # constant entries stay 1 unless written below
        self.vals[self._slot_fric:self._slot_fric + self._fric_vals.size] = self._fric_vals
        return rows_a, cols_a

    def _cost(self, prm: QuadrupedMpcParams) -> None:
        """(9a): the constant diagonal P = 2 diag(w)."""
        n = self.n
        lx = np.concatenate([prm.weight_theta, prm.weight_p, prm.weight_omega, prm.weight_v,
                             np.full(12, prm.weight_q)]).astype(float)
        self.lu = np.concatenate([np.full(12, prm.weight_force),
                                  np.full(12, prm.weight_joint_velocity)])
        wx = np.tile(lx, (n + 1, 1))
        wx[-1] *= prm.terminal_weight_scale
        self.wdiag = np.concatenate([wx.ravel(), np.tile(self.lu, n), np.full(self.ns, prm.slack_quadratic_weight)])
        self.p = sp.diags(2.0 * self.wdiag, format="csc")
        self.slack_lin = prm.slack_linear_weight

    def _scaling(self, prm: QuadrupedMpcParams, rows_a: np.ndarray, cols_a: np.ndarray) -> None:
        """Scaling seen by OSQP: z = D z~, rows R A D; forces in units of force_scale_n."""
        n = self.n
        col = np.ones(self.nz)
        force_cols = self.nxv + (np.arange(n)[:, None] * NU + np.arange(12)).ravel()
        col[force_cols] = prm.force_scale_n
        rsc = np.ones(self.m)
        rsc[self.row_fric] = 1.0 / prm.force_scale_n
        ubox_force = self.row_ubox.start + (np.arange(n)[:, None] * NU + np.arange(12)).ravel()
        rsc[ubox_force] = 1.0 / prm.force_scale_n
        self.col_scale, self.row_scale = col, rsc
        self.slot_scale = rsc[rows_a] * col[cols_a]

    def osqp_matrices(self) -> tuple[sp.csc_matrix, np.ndarray, sp.csc_matrix, np.ndarray, np.ndarray]:
        """P, q, A (pattern, values 1), l, u for OSQP's setup, in the scaled variables."""
        col = self.col_scale
        a_pat = sp.csc_matrix((np.ones(self.nnz), self.a_indices, self.a_indptr), shape=(self.m, self.nz))
        return (sp.diags(2.0 * self.wdiag * col * col, format="csc"), np.zeros(self.nz), a_pat,
                -np.ones(self.m), np.ones(self.m))

    # ------------------------------------------------------------------ per solve
    def write_dynamics(self, ad: np.ndarray, bd: np.ndarray, gx: np.ndarray, gu: np.ndarray) -> None:
        """The values of rows B (Ad, Bd, negated) and C (G_x, G_u) at their slots."""
        n, vals = self.n, self.vals
        na, nb = self.ar.size, self.br.size
        vals[self.slot_dyn_a:self.slot_dyn_a + n * na] = -ad[:, self.ar, self.ac].ravel()
        vals[self.slot_dyn_b:self.slot_dyn_b + n * nb] = -bd[:, self.br, self.bc].ravel()
        vals[self.slot_gx:self.slot_gx + n * self.gxr.size] = gx[:, self.gxr, self.gxc].ravel()
        vals[self.slot_gu:self.slot_gu + n * self.gur.size] = gu[:, self.gur, self.guc].ravel()

    def write_collision(self, normals: np.ndarray) -> None:
        """The values of rows G, H: the x-y normal (rows, 2) and 1 on the slack."""
        n_rows = normals.shape[0]
        self.vals[self.slot_coll:self.slot_coll + 3 * n_rows] = np.column_stack(
            [normals, np.ones(n_rows)]).ravel()

    def bounds(self, x0: np.ndarray, c_dyn: np.ndarray, foot_rhs: np.ndarray, ulo: np.ndarray, uhi: np.ndarray,
               qlo: np.ndarray, qhi: np.ndarray, coll_lo: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """l, u of rows A-I (unscaled)."""
        lo = np.empty(self.m)
        hi = np.empty(self.m)
        lo[self.row_init] = hi[self.row_init] = x0
        lo[self.row_dyn] = hi[self.row_dyn] = c_dyn.ravel()
        lo[self.row_foot] = hi[self.row_foot] = foot_rhs.ravel()
        lo[self.row_fric] = -INF
        hi[self.row_fric] = 0.0
        lo[self.row_ubox], hi[self.row_ubox] = ulo.ravel(), uhi.ravel()
        lo[self.row_qbox] = np.tile(qlo, self.n)
        hi[self.row_qbox] = np.tile(qhi, self.n)
        lo[self.row_coll] = coll_lo
        hi[self.row_coll] = INF
        lo[self.row_slack] = 0.0
        hi[self.row_slack] = INF
        return lo, hi

    def linear_cost(self, xd: np.ndarray, ud: np.ndarray) -> tuple[np.ndarray, float]:
        """q and the constant of (9a) for the targets x^d, u^d (unscaled)."""
        n = self.n
        wx = self.wdiag[: self.nxv].reshape(n + 1, NX)
        qv = np.empty(self.nz)
        qv[: self.nxv] = (-2.0 * wx * xd).ravel()
        qv[self.nxv: self.nxv + self.nuv] = (-2.0 * self.lu * ud).ravel()
        qv[self.nxv + self.nuv:] = self.slack_lin
        const = float(np.sum(wx * xd * xd) + np.sum(self.lu * ud * ud))
        return qv, const

    def qp_data(self, qv: np.ndarray, lo: np.ndarray, hi: np.ndarray, const: float) -> QpData | None:
        """The QP with the values written (bounds clipped at OSQP's infinity); None if any
        number is not finite or a bound pair is not ordered."""
        ax = self.vals[self.perm]
        if not (np.all(np.isfinite(ax)) and np.all(np.isfinite(qv)) and not np.any(np.isnan(lo))
                and not np.any(np.isnan(hi)) and np.all(lo <= hi)):
            return None
        lo = np.clip(lo, -INF, INF)
        hi = np.clip(hi, -INF, INF)
        return QpData(self.p, qv, sp.csc_matrix((ax.copy(), self.a_indices, self.a_indptr),
                                                shape=(self.m, self.nz)), lo.copy(), hi.copy(), const)

    def osqp_update(self, qp: QpData) -> dict[str, np.ndarray]:
        """Arguments of OSQP's ``update`` for ``qp`` in the scaled variables."""
        rs, cs = self.row_scale, self.col_scale
        return dict(q=qp.q * cs, l=np.clip(qp.l * rs, -INF, INF), u=np.clip(qp.u * rs, -INF, INF),
                    Ax=(self.vals * self.slot_scale)[self.perm])

    def residual(self, qp: QpData, z: np.ndarray) -> float:
        """Max constraint violation of ``z``, force rows (friction, force box) in units of
        force_scale_n."""
        rs = self.row_scale
        az = qp.a @ z
        return float(max(np.max((qp.l - az) * rs), np.max((az - qp.u) * rs), 0.0))
