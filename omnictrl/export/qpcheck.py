"""An independent solve of the exported step's bounded QP, for checking it (tests, benchmarks):
the stagewise QP of ``omnictrl_qp.h`` written out densely and solved by qpOASES."""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..errors import ConfigError

__all__ = ["reference_qp_solution"]

_SOLVERS: dict = {}
_KEYS = ("A", "B", "b", "Qd", "q", "Rd", "r", "ulo", "uhi", "nrow", "C", "D", "glo", "ghi", "rho", "x0")


def _check(qp) -> None:
    """A ConfigError unless ``qp`` is what :meth:`CController.last_qp` returns (keys and shapes)."""
    want = "the dict CController.last_qp() returns"
    if not isinstance(qp, dict):
        raise ConfigError.field("qp", type(qp).__name__, want)
    missing = [k for k in _KEYS if k not in qp]
    if missing:
        raise ConfigError.field("qp", f"no {', '.join(missing)}", want)
    try:
        N, nu = np.shape(qp["r"])
        ok = np.shape(qp["A"]) == (N, 6, 6) and np.shape(qp["B"]) == (N, 6, nu) and np.shape(qp["x0"]) == (6,) and len(qp["nrow"]) == N + 1
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise ConfigError.field("qp", "arrays of mismatched shapes", want)


def _solver(nv: int, nrow: int) -> ca.Function:
    """qpOASES for a dense QP of this size, made once (each instance prints its banner)."""
    key = (nv, nrow)
    if key not in _SOLVERS:
        _SOLVERS[key] = ca.conic("reference", "qpoases", {"h": ca.Sparsity.dense(nv, nv), "a": ca.Sparsity.dense(nrow, nv)},
                                 {"printLevel": "none", "error_on_fail": True, "terminationTolerance": 1e-12})
    return _SOLVERS[key]


def reference_qp_solution(qp: dict) -> tuple[np.ndarray, np.ndarray]:
    """An independent solution of the exported step's bounded QP: the QP of
    :meth:`CController.last_qp` written out as one dense QP in ``(x_1..x_N, u, slacks)`` (the
    soft rows with a slack per side and its penalty as a cost) and solved by qpOASES, an
    active-set method, to 1e-12.

    Returns
    -------
    u : numpy.ndarray, shape (N, nu)
        The torque deviations (N m) of the solution (compare with ``last_qp()["u"]``).
    slacks : numpy.ndarray
        The soft rows' slacks, two per row (upper, lower side), stage after stage.
    """
    _check(qp)
    A, B, b, Qd, q, Rd, r = (np.asarray(qp[k], dtype=float) for k in ("A", "B", "b", "Qd", "q", "Rd", "r"))
    N, nu = r.shape
    rows = [(k, j) for k in range(N + 1) for j in range(int(qp["nrow"][k]))]
    nxv, nuv, ns = 6 * N, nu * N, 2 * len(rows)
    nv = nxv + nuv + ns
    H, g = np.zeros((nv, nv)), np.zeros(nv)
    X = lambda k: slice(6 * (k - 1), 6 * k)  # noqa: E731  (x_k, k >= 1)
    U = lambda k: slice(nxv + nu * k, nxv + nu * (k + 1))  # noqa: E731
    for k in range(1, N + 1):
        H[X(k), X(k)] = np.diag(Qd[k])
        g[X(k)] = q[k]
    for k in range(N):
        H[U(k), U(k)] = np.diag(Rd[k])
        g[U(k)] = r[k]
    x0 = qp["x0"]
    G, lo, hi = [], [], []
    for k in range(N):  # x_{k+1} - A x_k - B u_k = b_k (+ A x_0 at k = 0)
        row = np.zeros((6, nv))
        row[:, X(k + 1)] = np.eye(6)
        if k > 0:
            row[:, X(k)] = -A[k]
        row[:, U(k)] = -B[k]
        rhs = b[k] + (A[0] @ x0 if k == 0 else 0.0)
        G += list(row)
        lo += list(rhs)
        hi += list(rhs)
    for s, (k, j) in enumerate(rows):  # glo - s_lo <= C x_k + D u_k <= ghi + s_hi
        c, d = qp["C"][k, j], qp["D"][k, j]
        const = c @ x0 if k == 0 else 0.0
        for side in (0, 1):
            row = np.zeros(nv)
            if k > 0:
                row[X(k)] = c
            if k < N:
                row[U(k)] = d
            sl = nxv + nuv + 2 * s + side
            if side == 0:
                row[sl] = -1.0
                G.append(row), lo.append(-np.inf), hi.append(qp["ghi"][k, j] - const)
            else:
                row[sl] = 1.0
                G.append(row), lo.append(qp["glo"][k, j] - const), hi.append(np.inf)
            g[sl] = qp["rho"][k, j]
    G = np.array(G)
    lbx, ubx = np.full(nv, -np.inf), np.full(nv, np.inf)
    lbx[nxv : nxv + nuv], ubx[nxv : nxv + nuv] = qp["ulo"].ravel(), qp["uhi"].ravel()
    lbx[nxv + nuv :] = 0.0
    solver = _solver(nv, G.shape[0])
    sol = solver(h=H, g=g, a=G, lba=lo, uba=hi, lbx=lbx, ubx=ubx)
    z = np.array(sol["x"]).ravel()
    return z[nxv : nxv + nuv].reshape(N, nu), z[nxv + nuv :]
