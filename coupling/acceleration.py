"""Accelerations of the implicit coupling, one class each behind one interface, as preCICE
structures them; the fallback chain between them as data (:data:`FALLBACK`).

The serial-implicit scheme iterates on the fixed point u = H(x): x the end-of-window
displacement guess, H one fluid and one structure solve, r = H(x) - x. Each iteration that has
not converged asks an :class:`Acceleration` for the next guess x_{k+1} from x_k, r_k and
H(x_k) = u_k:

- :class:`ConstantRelaxation` (``constant``; ``none``: omega = 1): x <- x + omega r;
- :class:`Aitken`: omega_k = -omega_{k-1} r_{k-1}.(r_k - r_{k-1}) / |r_k - r_{k-1}|^2;
- :class:`IQNILS` (Degroote et al. 2009): x <- H(x_k) + W alpha, alpha = argmin |V alpha + r_k|
  over the secant pairs (:class:`Secants`) of this window and the last ``time_windows_reused``;
- :class:`IQNIMVJ` (Lindner et al. 2015): x <- H(x_k) - J r_k + (W - J V) alpha with this
  window's pairs alone, the inverse Jacobian J carried from window to window.

:class:`Chain` drives a window: the configured acceleration first, and, when it gives up (a
residual above the one before from the window's third on, or a quasi-Newton step longer than
``QN_STEP_LIMIT`` |r_k|), the next one of :data:`FALLBACK` for the rest of the window. Why the
chain is as it is: docs/method/coupling.md#the-fallback-chain, docs/decisions/0026, 0028, 0029.
"""
from __future__ import annotations

import copy
import math

import numpy as np

__all__ = ["FALLBACK", "QUASI_NEWTON", "QN_STEP_LIMIT", "IQN_FILTER", "Acceleration",
           "ConstantRelaxation", "Aitken", "QuasiNewton", "IQNILS", "IQNIMVJ", "Secants", "Chain"]

#: the acceleration a window falls back to when the one before gives up
FALLBACK = {"iqn-imvj": "iqn-ils", "iqn-ils": "aitken"}

#: the quasi-Newton accelerations: they keep secant pairs of H, which must be a function of the
#: guess alone (the wall's velocity follows the guess by Newmark's rule)
QUASI_NEWTON = ("iqn-ils", "iqn-imvj")

#: a quasi-Newton step may move the guess from H(x_k) by at most this many |r_k|: for an
#: added-mass interface (H's Jacobian -lambda, lambda > 0) the exact step moves it by
#: lambda/(1 + lambda) |r_k| < |r_k|; a longer one is the secant model extrapolating from
#: secants that do not describe this window, and is rejected (docs/decisions/0029)
QN_STEP_LIMIT = 3.0

#: secants whose QR diagonal is below this fraction of the largest are dropped
IQN_FILTER = 1e-3


def _norm(a: np.ndarray) -> float:
    return float(np.sqrt(np.sum(a * a)))


def independent(Vc, Wc, filter_=IQN_FILTER):
    """Columns V, W of the secant pairs ``Vc``, ``Wc`` (newest first), without those whose QR
    diagonal is below ``filter_`` of the largest (near-dependent secants); None: none left."""
    V = np.stack([c.ravel() for c in Vc], axis=1)
    W = np.stack([c.ravel() for c in Wc], axis=1)
    d = np.abs(np.diag(np.linalg.qr(V, mode="r")))
    keep = d > filter_ * d.max()
    if not keep.any():
        return None
    return V[:, keep], W[:, keep]


class Secants:
    """The secant pairs of H, V_i = r_i - r_{i-1}, W_i = H(x_i) - H(x_{i-1}): this window's
    (however x moved) and those of the last ``reused`` windows (forgotten when dt changes: the
    interface Jacobian depends on it)."""

    def __init__(self, reused: int):
        self.reused = reused
        self.history: list[tuple[list, list]] = []   # (V columns, W columns) per window
        self.V: list[np.ndarray] = []
        self.W: list[np.ndarray] = []
        self._last = None

    def start_window(self, forget: bool) -> None:
        if forget:
            self.history.clear()
        self.V, self.W, self._last = [], [], None    # new lists: the history keeps the old

    def add(self, r, u) -> None:
        if self._last is not None:
            self.V.append(r - self._last[0])
            self.W.append(u - self._last[1])
        self._last = (r, u)

    def newest_first(self) -> tuple[list, list]:
        """This window's pairs, then the reused windows', each newest first."""
        Vc, Wc = list(reversed(self.V)), list(reversed(self.W))
        for Vh, Wh in reversed(self.history):
            Vc.extend(reversed(Vh))
            Wc.extend(reversed(Wh))
        return Vc, Wc

    def window_pairs(self, filter_=IQN_FILTER):
        """This window's pairs as columns (V, W), newest first, at most as many as the
        unknowns, the near-dependent ones dropped; None: none."""
        if not self.V:
            return None
        cap = min(len(self.V), self.V[0].size)
        return independent(list(reversed(self.V[-cap:])), list(reversed(self.W[-cap:])), filter_)

    def end_window(self) -> None:
        """This window's pairs join the reused ones."""
        if self.reused > 0:
            if self.V:
                self.history.append((self.V, self.W))
            del self.history[:-self.reused]


class Acceleration:
    """One acceleration: the next guess x_{k+1} from x_k, r_k = H(x_k) - x_k and u_k = H(x_k),
    and its memory across windows. ``omega`` is the last relaxation factor taken (nan: a
    quasi-Newton step)."""

    name = ""

    def __init__(self, omega0: float):
        self.omega0 = omega0
        self.omega = omega0

    def start_window(self, forget: bool) -> None:
        """A new window (``forget``: dt changed, a Jacobian of the old dt is no use)."""

    def next_guess(self, x, r, u, secants: Secants):
        """x_{k+1}; None: the acceleration gives up (its step is past ``QN_STEP_LIMIT``)."""
        raise NotImplementedError

    def give_up(self) -> None:
        """The window goes on with the next acceleration of :data:`FALLBACK`."""

    def end_window(self, converged: bool, active: bool, secants: Secants) -> None:
        """The window's end (``active``: this one made its last guess): memory for the next."""

    def checkpoint(self) -> dict:
        return {}

    def restore(self, d: dict) -> None:
        pass


class ConstantRelaxation(Acceleration):
    """x_{k+1} = x_k + omega0 r_k (``constant``; ``none``: omega0 = 1, x_{k+1} = H(x_k))."""

    def __init__(self, omega0: float, name: str = "constant"):
        super().__init__(omega0)
        self.name = name

    def next_guess(self, x, r, u, secants):
        self.omega = self.omega0
        return x + self.omega * r


class Aitken(Acceleration):
    """x_{k+1} = x_k + omega_k r_k, omega_k = -omega_{k-1} r_{k-1}.(r_k - r_{k-1}) /
    |r_k - r_{k-1}|^2, from omega0 at a window's first step or, with ``carry``, the last
    window's final omega (capped at 1; Kuettler & Wall 2008)."""

    name = "aitken"

    def __init__(self, omega0: float, carry: bool):
        super().__init__(omega0)
        self.carry = carry
        self.omega_last = None        # the last window's final omega
        self.r_old = None

    def start_window(self, forget):
        self.r_old = None

    def next_guess(self, x, r, u, secants):
        if self.r_old is None:
            self.omega = self.omega0
            wl = self.omega_last
            if self.carry and wl is not None and wl > 0.0:
                self.omega = min(wl, 1.0)
        else:
            dr = r - self.r_old
            den = float(np.sum(dr * dr))
            if den > 0.0:
                self.omega = -self.omega * float(np.sum(self.r_old * dr)) / den
        self.r_old = r
        return x + self.omega * r

    def end_window(self, converged, active, secants):
        if active and self.r_old is not None and math.isfinite(self.omega):
            self.omega_last = self.omega

    def checkpoint(self):
        return {"omega_last": self.omega_last}

    def restore(self, d):
        self.omega_last = d.get("omega_last", self.omega_last)


def ils_step(r, u, secants: Secants, filter_=IQN_FILTER):
    """IQN-ILS's guess H(x_k) + W alpha, alpha = argmin |V alpha + r_k|, over this window's and
    the reused windows' pairs, newest first, at most as many as the unknowns, near-dependent
    ones dropped; None: no pairs."""
    Vc, Wc = secants.newest_first()
    if not Vc:
        return None
    cap = max(1, min(len(Vc), r.size))
    pairs = independent(Vc[:cap], Wc[:cap], filter_)
    if pairs is None:
        return None
    V, W = pairs
    alpha = np.linalg.lstsq(V, -r.ravel(), rcond=None)[0]
    return u + (W @ alpha).reshape(u.shape)


class QuasiNewton(Acceleration):
    """A secant step (:meth:`step`), x_k + omega0 r_k while it has no pairs; a step that moves
    the guess from H(x_k) by more than ``STEP_LIMIT`` |r_k| gives up."""

    STEP_LIMIT = QN_STEP_LIMIT
    FILTER = IQN_FILTER

    def step(self, r, u, secants):
        """The quasi-Newton guess; None: no secant pairs."""
        raise NotImplementedError

    def next_guess(self, x, r, u, secants):
        x_new = self.step(r, u, secants)
        if x_new is None:
            self.omega = self.omega0
            return x + self.omega * r
        if not _norm(x_new - u) <= self.STEP_LIMIT * _norm(r):
            return None
        self.omega = math.nan
        return x_new


class IQNILS(QuasiNewton):
    """IQN-ILS (:func:`ils_step`). ``fallbacks``: the windows it handed on."""

    name = "iqn-ils"

    def __init__(self, omega0: float):
        super().__init__(omega0)
        self.fallbacks = 0

    def step(self, r, u, secants):
        return ils_step(r, u, secants, self.FILTER)

    def give_up(self):
        self.fallbacks += 1

    def checkpoint(self):
        return {"iqn_fallbacks": self.fallbacks}

    def restore(self, d):
        self.fallbacks = d.get("iqn_fallbacks", self.fallbacks)


class IQNIMVJ(QuasiNewton):
    """x_{k+1} = H(x_k) - J r_k + (W - J V) alpha, alpha = argmin |V alpha + r_k| with this
    window's pairs alone; at a window's end, if it converged on IMVJ, J <- J + (W - J V) V^+
    (the matrix nearest J that maps V onto W), else J is dropped. Without a J (the first window,
    those after a drop or a change of dt) the step is IQN-ILS's. ``restarts``: Js dropped by a
    window that gave up."""

    name = "iqn-imvj"

    def __init__(self, omega0: float):
        super().__init__(omega0)
        self.J = None
        self.restarts = 0

    def start_window(self, forget):
        if forget:
            self.J = None

    def step(self, r, u, secants):
        if self.J is None:
            return ils_step(r, u, secants, self.FILTER)
        rf = r.ravel()
        Jp = self.J
        x = u.ravel() - Jp @ rf
        pairs = secants.window_pairs(self.FILTER)
        if pairs is not None:
            V, W = pairs
            alpha = np.linalg.lstsq(V, -rf, rcond=None)[0]
            x += (W - Jp @ V) @ alpha
        return x.reshape(u.shape)

    def give_up(self):
        if self.J is not None:
            self.J = None
            self.restarts += 1

    def end_window(self, converged, active, secants):
        if not (active and converged):
            self.J = None
            return
        pairs = secants.window_pairs(self.FILTER)
        if pairs is None:
            return
        V, W = pairs
        Jp = self.J
        self.J = W @ np.linalg.pinv(V) if Jp is None else Jp + (W - Jp @ V) @ np.linalg.pinv(V)

    def checkpoint(self):
        return {"imvj_J": self.J, "imvj_restarts": self.restarts}

    def restore(self, d):
        self.J = d.get("imvj_J", self.J)
        self.restarts = d.get("imvj_restarts", self.restarts)


def make(name: str, cfg, head: bool) -> Acceleration:
    """The acceleration ``name`` with the ``[coupling]`` settings (``head``: the configured one,
    not a fallback: only that one carries Aitken's omega)."""
    omega0 = cfg.initial_relaxation
    if name == "none":
        return ConstantRelaxation(1.0, "none")
    if name == "constant":
        return ConstantRelaxation(omega0)
    if name == "aitken":
        return Aitken(omega0, carry=head and cfg.aitken_carry)
    return {"iqn-ils": IQNILS, "iqn-imvj": IQNIMVJ}[name](omega0)


class Chain:
    """The configured acceleration and those of :data:`FALLBACK` after it; each window starts on
    the first, and steps down the chain when the active one gives up: a residual above the one
    before from the window's third on, or a step past ``QN_STEP_LIMIT`` (counted once an
    iteration in ``qn_step_rejects``, however many steps down it takes)."""

    #: what a checkpoint of the chain holds
    STATE = ("iqn_dt", "iqn_history", "imvj_J", "omega_last", "iqn_fallbacks", "imvj_restarts",
             "qn_step_rejects")

    def __init__(self, cfg):
        names = [cfg.acceleration]
        while names[-1] in FALLBACK:
            names.append(FALLBACK[names[-1]])
        self.members = {n: make(n, cfg, i == 0) for i, n in enumerate(names)}
        self.head = self.members[names[0]]
        self.quasi_newton = cfg.acceleration in QUASI_NEWTON
        self.secants = Secants(cfg.time_windows_reused)
        self.omega0 = cfg.initial_relaxation
        self.dt = None                       # the window dt the secants and J are of
        self.qn_step_rejects = 0
        self.active, self.omega = self.head, self.omega0

    def start_window(self, window_dt: float) -> None:
        forget = self.dt is not None and window_dt != self.dt
        self.dt = window_dt
        self.secants.start_window(forget)
        for m in self.members.values():
            m.start_window(forget)
        self.active, self.omega = self.head, self.omega0

    def _fall_back(self) -> None:
        self.active.give_up()
        self.active = self.members[FALLBACK[self.active.name]]

    def next_guess(self, x, r, u, residuals: list[float]):
        """x_{k+1} from x_k, r_k, u_k = H(x_k) and the window's residuals so far (the last:
        r_k's)."""
        if self.quasi_newton:
            self.secants.add(r, u)
        if (len(residuals) > 2 and residuals[-1] > residuals[-2]
                and self.active.name in FALLBACK):
            self._fall_back()                # a step raised the residual
        x_new = self.active.next_guess(x, r, u, self.secants)
        if x_new is None:
            self.qn_step_rejects += 1
            while x_new is None:             # a step too long: down the chain
                self._fall_back()
                x_new = self.active.next_guess(x, r, u, self.secants)
        self.omega = self.active.omega
        return x_new

    def end_window(self, converged: bool) -> None:
        if self.quasi_newton:
            self.secants.end_window()
        for m in self.members.values():
            m.end_window(converged, m is self.active, self.secants)

    def counters(self) -> dict[str, int]:
        """How often the chain was stepped down (0 for a step that is not in the chain)."""
        ils, imvj = self.members.get("iqn-ils"), self.members.get("iqn-imvj")
        return {"iqn_fallbacks": ils.fallbacks if ils else 0,
                "qn_step_rejects": self.qn_step_rejects,
                "imvj_restarts": imvj.restarts if imvj else 0}

    def summary(self) -> dict[str, int]:
        """The counters of the quasi-Newton accelerations configured."""
        c = self.counters()
        if not self.quasi_newton:
            return {}
        if "iqn-imvj" not in self.members:
            del c["imvj_restarts"]
        return c

    def checkpoint(self) -> dict:
        d = {"iqn_dt": self.dt, "iqn_history": self.secants.history,
             "qn_step_rejects": self.qn_step_rejects}
        for m in self.members.values():
            d.update(m.checkpoint())
        return copy.deepcopy(d)

    def restore(self, d: dict) -> None:
        """What :meth:`checkpoint` wrote (keys of ``STATE``; those missing are kept)."""
        d = copy.deepcopy(d)
        self.dt = d.get("iqn_dt", self.dt)
        self.secants.history = d.get("iqn_history", self.secants.history)
        self.qn_step_rejects = d.get("qn_step_rejects", self.qn_step_rejects)
        for m in self.members.values():
            m.restore(d)
