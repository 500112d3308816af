"""SLSQP without ``scipy.optimize.minimize``'s wrapper: the same compiled iteration
(``scipy.optimize._slsqplib.slsqp``, scipy 1.17) driven by a plain loop, for the blend NLP of
``services.timescaler.fastest`` (16 to 28 variables, hundreds of constraint rows, a few
hundred iterations a plan).

``minimize`` wraps the objective in a ``ScalarFunction`` (copies and comparisons of x at every
call), the constraints in dicts evaluated through helpers, and standardises bounds and
constraints at every call; on the Adept cycle that wrapper took about a tenth of the plan.
:func:`minimize_slsqp` calls the compiled step with the same arrays, initial state and
workspace as ``scipy.optimize._slsqp_py._minimize_slsqp`` and evaluates the functions at the
same points, so the iterates and the result are the same bit for bit
(``tests/services/timescaler/test_slsqp.py`` compares them with ``minimize`` on the blends
of the examples).  With another scipy (or without the private module) it is ``minimize``
itself: :func:`direct` says which.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

__all__ = ["Result", "direct", "minimize_slsqp"]

#: the compiled step once looked up (:func:`direct`): [the function or None]
_STEP: list = []


def direct() -> bool:
    """Whether the compiled step is driven directly (scipy 1.17, whose step this loop was
    written against and compared with); scipy is imported here, on the first solve, not
    when the planner is imported (start-up)."""
    if not _STEP:
        import scipy
        import scipy.optimize  # loads the compiled libraries (and their BLAS) as minimize does
        try:
            from scipy.optimize._slsqplib import slsqp
        except ImportError:             # pragma: no cover - another scipy
            slsqp = None
        version = tuple(int(p) for p in scipy.__version__.split(".")[:2] if p.isdigit())
        _STEP.append(slsqp if version == (1, 17) else None)
    return _STEP[0] is not None


#: f(x) -> (value, gradient (n,))
Objective = Callable[[np.ndarray], tuple[float, np.ndarray]]
#: c(x) -> (values (m,), Jacobian (m, n)); an inequality is c >= 0, an equality c == 0
Constraint = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]


@dataclass(frozen=True)
class Result:
    """What the NLP's callers read of ``scipy.optimize.OptimizeResult``: ``x`` (n,), ``fun``,
    ``nit`` (iterations), ``status`` (SLSQP's exit mode) and ``success`` (mode 0)."""

    x: np.ndarray
    fun: float
    nit: int
    status: int
    success: bool


def minimize_slsqp(objective: Objective, x0: np.ndarray, bounds: list[tuple[float, float]],
                   ineq: Constraint, eq: Constraint | None = None, extra_ineq: Constraint | None = None,
                   maxiter: int = 100, ftol: float = 1e-6, use_step: bool | None = None) -> Result:
    """Minimise ``objective`` over finite ``bounds`` (one (low, high) a variable) subject to
    ``ineq(x) >= 0``, ``extra_ineq(x) >= 0`` (after ``ineq``'s rows) and ``eq(x) == 0``, from
    ``x0``; exactly what ``minimize(objective, x0, jac=True, method="SLSQP", bounds=bounds,
    constraints=[ineq, eq or extra_ineq], options={"maxiter": maxiter, "ftol": ftol})`` returns
    (``use_step`` False: that call itself; None: :func:`direct`)."""
    if not (direct() if use_step is None else use_step):
        return _by_minimize(objective, x0, bounds, ineq, eq, extra_ineq, maxiter, ftol)
    direct()
    _step = _STEP[0]
    bnds = np.array(bounds, dtype=float)
    xl, xu = bnds[:, 0].copy(), bnds[:, 1].copy()
    if not (np.all(np.isfinite(bnds)) and np.all(xl <= xu)):
        raise ValueError("minimize_slsqp: finite bounds with low <= high")
    x = np.clip(np.asarray(x0, dtype=float).reshape(-1), xl, xu)
    n = x.size
    parts = [c for c in (eq, ineq, extra_ineq) if c is not None]   # SLSQP wants the equalities first
    meq = 0 if eq is None else eq(x)[0].size
    m = sum(c(x)[0].size for c in parts)
    state = {"acc": ftol, "alpha": 0.0, "f0": 0.0, "gs": 0.0, "h1": 0.0, "h2": 0.0, "h3": 0.0, "h4": 0.0,
             "t": 0.0, "t0": 0.0, "tol": 10.0 * ftol, "exact": 0, "inconsistent": 0, "reset": 0, "iter": 0,
             "itermax": int(maxiter), "line": 0, "m": m, "meq": meq, "mode": 0, "n": n}
    indices = np.zeros([max(m + 2 * n + 2, 1)], dtype=np.int32)
    size = n * (n + 1) // 2 + 3 * m * n - (m + 5 * n + 7) * meq + 9 * m + 8 * n * n + 35 * n + meq * meq + 28
    if m - meq == 0:
        size += 2 * n * (n + 1)
    buffer = np.zeros(max(size, 1), dtype=np.float64)
    mult = np.zeros([max(1, m + 2 * n + 2)], dtype=np.float64)
    C = np.zeros([max(1, m), n], dtype=np.float64, order="F")
    d = np.zeros([max(1, m)], dtype=np.float64)

    def fill(values: bool) -> None:
        row = 0
        for c in parts:
            v, jac = c(x)
            if values:
                d[row:row + v.size] = v
            else:
                C[row:row + v.size, :] = np.atleast_2d(jac)
            row += v.size

    fx, grad = objective(x.copy())
    at = x.copy()                       # where fx and grad were evaluated
    g = np.atleast_1d(np.asarray(grad, dtype=float)).copy()
    fill(False)
    fill(True)
    while True:
        _step(state, fx, g, C, d, x, mult, xl, xu, buffer, indices)
        if state["mode"] == 1:          # the objective and the constraints at the new x
            fx, grad = objective(x.copy())
            at = x.copy()
            fill(True)
        if state["mode"] == -1:         # their gradients (at the x of the last values)
            if not np.array_equal(x, at):
                fx, grad = objective(x.copy())
                at = x.copy()
            g = np.atleast_1d(np.asarray(grad, dtype=float)).copy()
            fill(False)
        if abs(state["mode"]) != 1:
            break
    mode = int(state["mode"])
    return Result(x, float(fx), int(state["iter"]), mode, mode == 0)


def _by_minimize(objective: Objective, x0: np.ndarray, bounds: list[tuple[float, float]], ineq: Constraint,
                 eq: Constraint | None, extra_ineq: Constraint | None, maxiter: int, ftol: float) -> Result:
    from scipy.optimize import minimize
    cons = [{"type": "ineq", "fun": lambda x: ineq(x)[0], "jac": lambda x: ineq(x)[1]}]
    if eq is not None:
        cons.append({"type": "eq", "fun": lambda x: eq(x)[0], "jac": lambda x: eq(x)[1]})
    if extra_ineq is not None:
        cons.append({"type": "ineq", "fun": lambda x: extra_ineq(x)[0], "jac": lambda x: extra_ineq(x)[1]})
    res = minimize(objective, x0, jac=True, method="SLSQP", bounds=bounds, constraints=cons,
                   options={"maxiter": maxiter, "ftol": ftol})
    return Result(np.asarray(res.x), float(res.fun), int(res.nit), int(res.status), bool(res.success))
