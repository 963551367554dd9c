"""The generalized plant: the one place a control problem is turned into P: [w; u] -> [z; y].

Every H-inf design path builds a :class:`GeneralizedPlant` and hands it to
:func:`quadhinf.design.synthesis.hinfsyn` (python-control's ``augw`` -> ``hinfsyn`` split; RobustAndOptimalControl.jl's
``ExtendedStateSpace``). The same object closes the loop with any controller (:meth:`GeneralizedPlant.lft`), so
the weighted closed loop ``[Ws S; Wu K S; W T]`` of a design, of a reduced or a PID controller, is built here and
nowhere else.
"""

from __future__ import annotations

from dataclasses import dataclass

import control as ct
import numpy as np

from quadhinf._lti import as_ss, matrices

__all__ = ["GeneralizedPlant"]


@dataclass(frozen=True, repr=False)
class GeneralizedPlant:
    """P mapping exogenous inputs ``w`` and controls ``u`` to errors ``z`` and measurements ``y``.

    ``A, B, C, D`` are partitioned as ``B = [B1 B2]`` (``nw``, ``nu`` columns) and ``C = [C1; C2]`` (``nz``,
    ``ny`` rows). ``z_names`` labels the error channels (e.g. ``("WsS", "WuU", "WT")`` for mixed sensitivity).
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    nw: int
    nu: int
    nz: int
    ny: int
    z_names: tuple[str, ...] = ()

    # -- construction -------------------------------------------------------------------------------------
    @classmethod
    def from_ss(cls, P, *, nu: int = 1, ny: int = 1, z_names: tuple[str, ...] = ()) -> GeneralizedPlant:
        """Partition a continuous state-space model: its last ``nu`` inputs are controls, its last ``ny``
        outputs measurements."""
        Ps = as_ss("P", P, siso=False)
        A, B, C, D = matrices(Ps)
        for name, k, total in (("nu", nu, B.shape[1]), ("ny", ny, C.shape[0])):
            if not isinstance(k, (int, np.integer)) or isinstance(k, bool) or not 0 < k < total:
                raise ValueError(f"{name} must be an integer in 1..{total - 1} for this P, got {k!r}")
        return cls(A, B, C, D, B.shape[1] - nu, nu, C.shape[0] - ny, ny, tuple(z_names))

    @classmethod
    def mixsyn(cls, G, *, Ws, Wu, W) -> GeneralizedPlant:
        """``augw``: z = [Ws e; Wu u; W G u], y = e = w - G u, the paper's error-feedback loop u = K e.

        States are those of G, Ws, Wu and W once each, in that order. ``G`` and the weights are SISO
        (TransferFunction, StateSpace or a number for a constant weight).
        """
        Ag, Bg, Cg, Dg = matrices(as_ss("G", G))
        As, Bs, Cs, Ds = matrices(as_ss("Ws", Ws))
        Au, Bu, Cu, Du = matrices(as_ss("Wu", Wu))
        Aw, Bw, Cw, Dw = matrices(as_ss("W", W))
        ng, ns, nu = Ag.shape[0], As.shape[0], Au.shape[0]
        n = ng + ns + nu + Aw.shape[0]
        ig, is_, iu, iw = 0, ng, ng + ns, ng + ns + nu
        A = np.zeros((n, n))
        B = np.zeros((n, 2))
        C = np.zeros((4, n))
        D = np.zeros((4, 2))
        dg = Dg[0, 0]
        A[ig:is_, ig:is_] = Ag
        B[ig:is_, 1] = Bg[:, 0]
        # Ws is driven by e = w - (Cg xg + dg u)
        A[is_:iu, is_:iu] = As
        A[is_:iu, ig:is_] = -Bs @ Cg
        B[is_:iu, 0] = Bs[:, 0]
        B[is_:iu, 1] = -Bs[:, 0] * dg
        A[iu:iw, iu:iw] = Au
        B[iu:iw, 1] = Bu[:, 0]
        # W is driven by the plant output
        A[iw:, iw:] = Aw
        A[iw:, ig:is_] = Bw @ Cg
        B[iw:, 1] = Bw[:, 0] * dg
        C[0, is_:iu] = Cs[0]
        C[0, ig:is_] = -Ds[0, 0] * Cg[0]
        D[0] = [Ds[0, 0], -Ds[0, 0] * dg]
        C[1, iu:iw] = Cu[0]
        D[1, 1] = Du[0, 0]
        C[2, iw:] = Cw[0]
        C[2, ig:is_] = Dw[0, 0] * Cg[0]
        D[2, 1] = Dw[0, 0] * dg
        C[3, ig:is_] = -Cg[0]
        D[3] = [1.0, -dg]
        return cls(A, B, C, D, 1, 1, 3, 1, ("WsS", "WuU", "WT"))

    # -- partitions ---------------------------------------------------------------------------------------
    @property
    def nstates(self) -> int:
        return self.A.shape[0]

    @property
    def B1(self) -> np.ndarray:
        return self.B[:, : self.nw]

    @property
    def B2(self) -> np.ndarray:
        return self.B[:, self.nw :]

    @property
    def C1(self) -> np.ndarray:
        return self.C[: self.nz]

    @property
    def C2(self) -> np.ndarray:
        return self.C[self.nz :]

    @property
    def D11(self) -> np.ndarray:
        return self.D[: self.nz, : self.nw]

    @property
    def D12(self) -> np.ndarray:
        return self.D[: self.nz, self.nw :]

    @property
    def D21(self) -> np.ndarray:
        return self.D[self.nz :, : self.nw]

    @property
    def D22(self) -> np.ndarray:
        return self.D[self.nz :, self.nw :]

    @property
    def ss(self) -> ct.StateSpace:
        """P as one python-control StateSpace (inputs [w, u], outputs [z, y])."""
        return ct.ss(self.A, self.B, self.C, self.D)

    def assumption_failures(self) -> list[str]:
        """The standard H-inf assumptions P violates at infinite frequency (empty when none): D12 of full column
        rank and D21 of full row rank. (The jw-axis rank conditions are checked by the solver.)"""
        out = []
        scale = 1e-12 * (1.0 + float(np.max(np.abs(self.D))) if self.D.size else 1.0)
        if np.linalg.matrix_rank(self.D12, tol=scale) < self.nu:
            out.append("D12 is not of full column rank: the control input reaches no error output at infinite "
                       "frequency")
        if np.linalg.matrix_rank(self.D21, tol=scale) < self.ny:
            out.append("D21 is not of full row rank: the measurement is not corrupted by every exogenous input at "
                       "infinite frequency")
        return out

    # -- closing the loop ---------------------------------------------------------------------------------
    def lft(self, K) -> ct.StateSpace:
        """The closed loop w -> z with u = K y (lower linear fractional transformation), continuous time.

        States: P's, then K's. Raises ``ValueError`` when the loop is not well posed (I - D22 Dk singular).
        """
        Ks = as_ss("K", K, siso=False)
        Ak, Bk, Ck, Dk = matrices(Ks)
        if Bk.shape[1] != self.ny or Ck.shape[0] != self.nu:
            raise ValueError(f"K must have {self.ny} input(s) and {self.nu} output(s), got {Bk.shape[1]} and "
                             f"{Ck.shape[0]}")
        n, nk = self.nstates, Ak.shape[0]
        M = np.eye(self.ny) - self.D22 @ Dk
        if np.linalg.cond(M) > 1e12:
            raise ValueError("the loop is not well posed: I - D22 K(inf) is singular")
        Minv = np.linalg.inv(M)
        # y = Minv (C2 x + D21 w + D22 Ck xk);  u = Ck xk + Dk y
        Ycx, Ycxk, Yw = Minv @ self.C2, Minv @ self.D22 @ Ck, Minv @ self.D21
        Ux, Uxk, Uw = Dk @ Ycx, Ck + Dk @ Ycxk, Dk @ Yw
        A = np.block([[self.A + self.B2 @ Ux, self.B2 @ Uxk], [Bk @ Ycx, Ak + Bk @ Ycxk]])
        B = np.vstack([self.B1 + self.B2 @ Uw, Bk @ Yw])
        C = np.hstack([self.C1 + self.D12 @ Ux, self.D12 @ Uxk])
        D = self.D11 + self.D12 @ Uw
        if n + nk == 0:
            return ct.ss([], [], [], D)
        return ct.ss(A, B, C, D)

    def __repr__(self) -> str:
        names = f", z={list(self.z_names)}" if self.z_names else ""
        return (f"GeneralizedPlant(states={self.nstates}, nw={self.nw}, nu={self.nu}, nz={self.nz}, "
                f"ny={self.ny}{names})")
