"""Constant-acceleration (CA) Kalman filters for a 3-vector force signal (SPEC §3.4, literature.md §5).

State ``x ∈ R⁹ = [F(3), Ḟ(3), F̈(3)]`` (block order: index ``3*o + a`` is derivative order ``o`` of
axis ``a``). Transition and process noise over an interval ``T`` (per axis, placed block-wise):

    A(T) = [[1, T, T²/2], [0, 1, T], [0, 0, 1]]
    Q(T) = q [[T⁵/20, T⁴/8, T³/6], [T⁴/8, T³/3, T²/2], [T³/6, T²/2, T]]

Q is the exact discretisation of a continuous white jerk of spectral density ``q`` (literature.md
§5.1): ``Q(T) = ∫₀ᵀ A(s) G q Gᵀ A(s)ᵀ ds`` with ``G = [0, 0, 1]ᵀ``.

Lazy prediction. Both pieces compose exactly over consecutive intervals:

    A(b) A(a) = A(a + b)                       (the CA transition is exp((a+b) N), N nilpotent)
    A(b) Q(a) A(b)ᵀ + Q(b) = Q(a + b)          (split the integral defining Q(a+b) at s = b)

so k predictions over ``dt₁ … dt_k`` followed by an update equal ONE prediction over
``T = Σ dtᵢ``. The filters therefore make ``predict(dt)`` a clock increment only, propagate the
mean and covariance once at the next update, and evaluate ``value`` in closed form
``F + T Ḟ + T²/2 F̈`` from the last posterior. ``x`` and ``P`` report the state at the current time.

Three filters, one channel each:

- :class:`SeedKalman` — the seed's filter (SPEC §3.4): H = I₉; the measurement is nine values,
  the force and its first and second finite-difference derivatives from consecutive
  measurements. Its R is the exact covariance of that vector for white sensor noise
  (:func:`fd_measurement_cov`). Until three measurements exist it updates on the force only.
- :class:`ForceKalman` — the usual force-only filter, H = [I 0 0], R = diag(σ²): three
  independent 3-state filters, one per axis (Q and R are block-diagonal per axis, so the 9-state
  form with a block-diagonal initial P is exactly those three filters).
- :class:`SteadyKalman` — the force-only filter with the constant steady-state gain from the
  discrete algebraic Riccati equation for the nominal sensor period (:func:`dare_gain`).

Initial covariance: unless given, ``P0`` is the steady-state prior covariance of the force-only
filter at the nominal period (the DARE solution), i.e. the filter starts as if it had been running.
``reset(None)`` leaves the filter uninitialised: the first measurement becomes the state
``[z, 0, 0]`` with covariance ``P0`` (a diffuse-prior start); ``value`` is zero until then.
"""

from __future__ import annotations

import math

import numpy as np

from powersteer.core.filters.base import StreamFilter, check_measurement
from powersteer.core.registry import register
from powersteer.core.schema import F, PosVec3, Section

__all__ = [
    "ca_transition",
    "white_jerk_q",
    "ca_transition9",
    "white_jerk_q9",
    "fd_measurement_weights",
    "fd_measurement_cov",
    "dare_gain",
    "SeedKalman",
    "ForceKalman",
    "SteadyKalman",
    "KalmanChannelParams",
    "channel_arrays",
]


class KalmanChannelParams(Section):
    measurement_std: PosVec3 = F(
        (0.3, 0.3, 0.08),
        "literature.md §5.1: seed max |noise| 1.15/1.06/0.31 N over 10 s is ~3.5-4 sigma",
    )
    jerk_psd: PosVec3 = F(
        (1.0e4, 1.0e4, 1.0e4),
        "literature.md §3.3/§5.3: white-jerk spectral density q = 1e4 gives ~half the noise at ~2 Hz peak",
    )
    derivative_r_scale: float = F(
        1.0,
        "seed 9-state filter: R of the finite-difference derivatives = scale x their exact variance "
        "(2 sigma²/dt², 6 sigma²/dt⁴); the seed tuned R by hand (SPEC §3.4)",
        gt=0.0,
    )


_INF = math.inf
#: entries kept per filter in the interval-keyed caches of A(T), Q(T) and R(h1, h0) (a 30 s tour
#: meets ~30 distinct intervals and ~60 interval pairs); a full cache is emptied and refilled
_CACHE_MAX = 256
_dposv = None  # LAPACK dposv (a Cholesky solve of a symmetric positive-definite system), bound by _load_lapack


def _load_lapack() -> None:
    """Bind scipy's LAPACK dposv on the first filter built (importing scipy takes seconds; the schema's
    readers need none of it)."""
    global _dposv
    if _dposv is None:
        from scipy.linalg import lapack

        _dposv = lapack.dposv

# Exponent/coefficient tables: A9(T) = _A_COEF * T**_A_POW, Q9(T) = q-mask * _Q_COEF * T**_Q_POW
_A_POW = np.zeros((9, 9))
_A_COEF = np.zeros((9, 9))
_Q_POW = np.zeros((9, 9))
_Q_COEF = np.zeros((9, 9))
for _o1 in range(3):
    for _o2 in range(3):
        for _a in range(3):
            _i, _j = 3 * _o1 + _a, 3 * _o2 + _a
            if _o2 >= _o1:
                _A_POW[_i, _j] = _o2 - _o1
                _A_COEF[_i, _j] = 1.0 / math.factorial(_o2 - _o1)
            _p = 5 - _o1 - _o2
            _Q_POW[_i, _j] = _p
            _Q_COEF[_i, _j] = 1.0 / (_p * math.factorial(2 - _o1) * math.factorial(2 - _o2))
del _o1, _o2, _a, _i, _j, _p


def ca_transition(dt: float) -> np.ndarray:
    """Per-axis CA transition A(dt) = [[1, dt, dt²/2], [0, 1, dt], [0, 0, 1]]."""
    return np.array([[1.0, dt, 0.5 * dt * dt], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])


def white_jerk_q(dt: float, q: float) -> np.ndarray:
    """Per-axis process noise of a continuous white jerk of spectral density ``q`` over ``dt``."""
    d2, d3 = dt * dt, dt * dt * dt
    d4, d5 = d2 * d2, d2 * d3
    return q * np.array(
        [[d5 / 20.0, d4 / 8.0, d3 / 6.0], [d4 / 8.0, d3 / 3.0, d2 / 2.0], [d3 / 6.0, d2 / 2.0, dt]]
    )


def ca_transition9(dt: float) -> np.ndarray:
    """The 9×9 CA transition in block order [F(3), Ḟ(3), F̈(3)]:
    [[I, dt I, dt²/2 I], [0, I, dt I], [0, 0, I]]."""
    return _A_COEF * np.power(dt, _A_POW)


def white_jerk_q9(dt: float, q: np.ndarray) -> np.ndarray:
    """The 9×9 white-jerk Q in block order, axis ``a`` with spectral density ``q[a]``."""
    return np.tile(np.asarray(q, dtype=np.float64), 3) * (_Q_COEF * np.power(dt, _Q_POW))


def fd_measurement_weights(h1: float, h0: float) -> np.ndarray:
    """Weights W (3×3): [z_k, D1_k, D2_k] = W [z_k, z_{k-1}, z_{k-2}] per axis.

    ``h1 = t_k − t_{k−1}``, ``h0 = t_{k−1} − t_{k−2}``. The derivatives are the backward difference
    ``D1_k = (z_k − z_{k−1})/h1`` and the second derivative of the parabola through the last three
    samples ``D2_k = 2 (D1_k − D1_{k−1})/(h1 + h0)``, which for uniform spacing h is the usual
    ``(z_k − 2 z_{k−1} + z_{k−2})/h²``.
    """
    c = 2.0 / (h1 + h0)
    return np.array(
        [
            [1.0, 0.0, 0.0],
            [1.0 / h1, -1.0 / h1, 0.0],
            [c / h1, -c * (1.0 / h1 + 1.0 / h0), c / h0],
        ]
    )


def fd_measurement_cov(sigma: float, h1: float, h0: float, r_scale: float = 1.0) -> np.ndarray:
    """Exact covariance (3×3, per axis) of [z_k, D1_k, D2_k] for white measurement noise σ.

    Derivation: with z_j = F(t_j) + v_j, v_j i.i.d. with variance σ², the noise of the measurement
    vector is W [v_k, v_{k−1}, v_{k−2}] (:func:`fd_measurement_weights`), so its covariance is
    ``R₀ = σ² W Wᵀ``. For uniform spacing h this is

        σ² [[1,    1/h,    1/h²],
            [1/h,  2/h²,   3/h³],
            [1/h², 3/h³,   6/h⁴]]

    — the FD derivatives are strongly correlated with the force sample they reuse, which a
    diagonal R would ignore. The derivative blocks are scaled by ``s = r_scale`` as
    ``R = D R₀ D`` with ``D = diag(1, √s, √s)`` (derivative variances × s, their cross-covariance
    with the force × √s), which keeps R positive definite for every s > 0. Note that consecutive
    measurement vectors share samples, so the measurement noise is not white in time; the seed's
    filter ignores that, and so does this one (it reproduces the seed).
    """
    w = fd_measurement_weights(h1, h0)
    r0 = (sigma * sigma) * (w @ w.T)
    d = np.array([1.0, math.sqrt(r_scale), math.sqrt(r_scale)])
    return r0 * np.outer(d, d)


def dare_gain(dt: float, q: float, r: float) -> tuple[np.ndarray, np.ndarray]:
    """Steady-state gain of the per-axis force-only CA filter: (K∞ (3,), prior covariance P (3×3)).

    ``P`` solves the filter Riccati equation P = A P Aᵀ − A P Hᵀ (H P Hᵀ + R)⁻¹ H P Aᵀ + Q, via
    ``scipy.linalg.solve_discrete_are(A.T, H.T, Q, R)`` (literature.md §5.3); K∞ = P Hᵀ (H P Hᵀ + R)⁻¹.
    """
    from scipy.linalg import solve_discrete_are

    a = ca_transition(dt)
    h = np.array([[1.0, 0.0, 0.0]])
    p = solve_discrete_are(a.T, h.T, white_jerk_q(dt, q), np.array([[r]]))
    p = 0.5 * (p + p.T)
    k = (p @ h.T / (h @ p @ h.T + r)).ravel()
    return k, p


def _per_axis_to_9(blocks: list[np.ndarray]) -> np.ndarray:
    """Place per-axis 3×3 blocks (order × order) into a 9×9 block-order matrix."""
    out = np.zeros((9, 9))
    for a, b in enumerate(blocks):
        out[a::3, a::3] = b
    return out


class _CAKalman(StreamFilter):
    """Shared machinery of the CA filters: lazy prediction, closed-form value, cached A(T), Q(T)."""

    __slots__ = (
        "sigma", "jerk_psd", "P0", "_x", "_P", "_xl", "_tau", "_init",
        "_cache_T", "_cache_A", "_cache_Q", "_q9mask", "_Rf", "_trans",
    )

    def __init__(
        self,
        nominal_period_s: float,
        measurement_std: np.ndarray,
        jerk_psd: np.ndarray,
        P0: np.ndarray | None = None,
    ) -> None:
        _load_lapack()
        super().__init__(nominal_period_s)
        self.sigma = _positive3(measurement_std, "measurement_std")
        self.jerk_psd = _positive3(jerk_psd, "jerk_psd")
        if P0 is None:
            P0 = _per_axis_to_9(
                [
                    dare_gain(self.nominal_period_s, q, s * s)[1]
                    for q, s in zip(self.jerk_psd, self.sigma, strict=True)
                ]
            )
        else:
            P0 = np.array(P0, dtype=np.float64)
            if P0.shape != (9, 9) or not np.all(np.isfinite(P0)):
                raise ValueError(f"P0 must be a finite 9×9 covariance, got shape {P0.shape}")
        self.P0 = P0
        self._q9mask = np.tile(self.jerk_psd, 3) * _Q_COEF
        self._Rf = np.diag(self.sigma * self.sigma)
        self._cache_T = -1.0
        self._cache_A = self._cache_Q = None
        self._trans: dict[float, tuple[np.ndarray, np.ndarray]] = {}
        self.reset()

    # ------------------------------------------------------------------ streaming interface
    def reset(self, z0: np.ndarray | None = None) -> None:
        self._P = self.P0.copy()
        self._tau = 0.0
        if z0 is None:
            self._x = np.zeros(9)
            self._init = False
        else:
            z, _ = check_measurement(z0)
            self._x = np.concatenate((z, np.zeros(6)))
            self._init = True
        self._xl = self._x.tolist()

    def predict(self, dt: float) -> None:
        if not 0.0 < dt < _INF:
            raise self._bad_dt(dt)
        self._tau += dt

    @property
    def value(self) -> np.ndarray:
        return np.array(self.value_list())

    def value_list(self) -> list[float]:
        x = self._xl
        t = self._tau
        h = 0.5 * t
        return [
            x[0] + t * (x[3] + h * x[6]),
            x[1] + t * (x[4] + h * x[7]),
            x[2] + t * (x[5] + h * x[8]),
        ]

    # ------------------------------------------------------------------ state at the current time
    @property
    def x(self) -> np.ndarray:
        """The state [F, Ḟ, F̈] (9,) propagated to the filter's current time (a copy)."""
        if self._tau == 0.0:
            return self._x.copy()
        return ca_transition9(self._tau) @ self._x

    @property
    def P(self) -> np.ndarray:
        """The state covariance (9×9) propagated to the filter's current time (a copy)."""
        if self._tau == 0.0:
            return self._P.copy()
        a, q = self._transition(self._tau)
        return a @ self._P @ a.T + q

    @property
    def time_since_update(self) -> float:
        """Seconds predicted since the last update."""
        return self._tau

    # ------------------------------------------------------------------ helpers
    def _transition(self, T: float) -> tuple[np.ndarray, np.ndarray]:
        """A(T), Q(T), cached on the exact interval: the intervals between samples take only a few
        distinct floating-point values (sums of the same control periods), so a lookup replaces the
        two 9×9 powers nearly always, with bit-identical results."""
        if T != self._cache_T:
            aq = self._trans.get(T)
            if aq is None:
                if len(self._trans) >= _CACHE_MAX:
                    self._trans.clear()
                aq = self._trans[T] = (_A_COEF * np.power(T, _A_POW), self._q9mask * np.power(T, _Q_POW))
            self._cache_A, self._cache_Q = aq
            self._cache_T = T
        return self._cache_A, self._cache_Q

    def _propagate(self) -> float:
        """Apply the pending prediction to x and P; return the interval T since the last update."""
        T = self._tau if self._tau > 0.0 else self.nominal_period_s
        a, q = self._transition(T)
        self._x = a @ self._x
        self._P = a @ self._P @ a.T + q
        self._tau = 0.0
        return T

    def _initialise(self, z: np.ndarray) -> None:
        self._x = np.concatenate((z, np.zeros(6)))
        self._P = self.P0.copy()
        self._tau = 0.0
        self._init = True

    def _update_force(self, z: np.ndarray) -> None:
        """Force-only update, H = [I 0 0], R = diag(σ²), on the already-propagated prior."""
        P = self._P
        s = P[:3, :3] + self._Rf
        k = _spd_solve(s, P[:3, :])  # K = P Hᵀ S⁻¹ = (S⁻¹ H P)ᵀ, S and P symmetric
        if k is None:
            self._initialise(z)
            return
        k = k.T
        self._x = self._x + k @ (z - self._x[:3])
        P = P - k @ P[:3, :]
        self._P = 0.5 * (P + P.T)  # see _symmetrise_note


#: _symmetrise_note: the update P = (I − K H) P is the textbook one (SPEC §3.4), but in floating
#: point its result is not exactly symmetric and that asymmetric part is not damped by the
#: recursion: unchecked it grows by ~10x per 1000 steps (measured: 3e-6 after 10 000 steps,
#: which then shows in x). Replacing P by its symmetric part after each update removes it; the
#: symmetric part is unchanged, so the filter stays the textbook one (and equals filterpy's
#: Joseph-form update to rounding).


def _spd_solve(s: np.ndarray, b: np.ndarray) -> np.ndarray | None:
    """Solve S X = B for symmetric positive-definite S (Cholesky, LAPACK dposv); None if S is not PD.

    S = H P Hᵀ + R is positive definite in exact arithmetic; it loses that numerically only when the
    prior is astronomically wide (a prediction over ≳10⁴ s without a measurement), and then the
    callers restart from the measurement, which is what the update would converge to anyway.
    """
    _c, x, info = _dposv(s, b)
    return None if info != 0 else x


def _positive3(v: np.ndarray, name: str) -> np.ndarray:
    arr = np.array(v, dtype=np.float64).reshape(-1)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)) or not np.all(arr > 0.0):
        raise ValueError(f"{name} must be three positive finite numbers (x, y, z), got {v!r}")
    return arr


class ForceKalman(_CAKalman):
    """Force-only CA Kalman filter (H = [I 0 0]): three independent 3-state filters, one per axis."""

    __slots__ = ()
    kind = "kalman"

    def update(self, z: np.ndarray) -> None:
        z, _ = check_measurement(z)
        if not self._init:
            self._initialise(z)
        else:
            self._propagate()
            self._update_force(z)
        self._xl = self._x.tolist()


class SeedKalman(_CAKalman):
    """The seed's 9-state CA filter with H = I₉ and a finite-difference derivative measurement.

    Measurement at update k: ``m = [z_k, D1_k, D2_k]`` with the finite differences of
    :func:`fd_measurement_weights` over the real intervals between updates; R (9×9) is
    :func:`fd_measurement_cov` per axis with the channel's σ and ``derivative_r_scale``. The update
    is the textbook one (SPEC §3.4): S = P + R, K = P S⁻¹, x = x + K (m − x), P = (I − K) P.
    The first two measurements (no second difference yet) use the force-only update.
    """

    __slots__ = ("derivative_r_scale", "gain", "_zp", "_d1p", "_d1", "_hp", "_n_meas", "_cache_h", "_cache_R",
                 "_rcache")
    kind = "seed_kalman"

    def __init__(
        self,
        nominal_period_s: float,
        measurement_std: np.ndarray,
        jerk_psd: np.ndarray,
        derivative_r_scale: float = 1.0,
        P0: np.ndarray | None = None,
    ) -> None:
        s = float(derivative_r_scale)
        if not 0.0 < s < _INF:
            raise ValueError(
                f"derivative_r_scale must be a positive finite number, got {derivative_r_scale!r}"
            )
        self.derivative_r_scale = s
        self._cache_h = None
        self._cache_R = None
        self._rcache: dict[tuple[float, float], np.ndarray] = {}
        super().__init__(nominal_period_s, measurement_std, jerk_psd, P0)

    def reset(self, z0: np.ndarray | None = None) -> None:
        super().reset(z0)
        self._zp = None  # previous measurement
        self._d1p = None  # previous first difference
        self._d1 = None  # this update's first difference, while it runs
        self._hp = 0.0  # interval before the previous measurement
        self._n_meas = 0
        self.gain = None

    def measurement_cov(self, h1: float, h0: float) -> np.ndarray:
        """The 9×9 R for intervals h1 = t_k − t_{k−1}, h0 = t_{k−1} − t_{k−2} (cached on the exact
        (h1, h0): the intervals repeat, see :meth:`_transition`). Treat it as read-only."""
        key = (h1, h0)
        if key != self._cache_h:
            R = self._rcache.get(key)
            if R is None:
                if len(self._rcache) >= _CACHE_MAX:
                    self._rcache.clear()
                R = self._rcache[key] = _per_axis_to_9(
                    [fd_measurement_cov(s, h1, h0, self.derivative_r_scale) for s in self.sigma]
                )
            self._cache_R = R
            self._cache_h = key
        return self._cache_R

    def update(self, z: np.ndarray) -> None:
        z, _ = check_measurement(z)
        n = self._n_meas
        if not self._init:
            self._initialise(z)
            h1 = self.nominal_period_s
        else:
            h1 = self._propagate()
            if n < 2:
                self._update_force(z)
            else:
                d1 = self._d1 = (z - self._zp) * (1.0 / h1)
                m = np.concatenate((z, d1, (d1 - self._d1p) * (2.0 / (h1 + self._hp))))
                P = self._P
                s = P + self.measurement_cov(h1, self._hp)
                k = _spd_solve(s, P)  # K = P S⁻¹ = (S⁻¹ P)ᵀ, S and P symmetric
                if k is None:
                    self._initialise(z)
                else:
                    k = k.T
                    self._x = self._x + k @ (m - self._x)
                    P = P - k @ P
                    self._P = 0.5 * (P + P.T)  # see _symmetrise_note
                    self.gain = k
        if n >= 1:
            d1 = self._d1
            # the first difference of this measurement (computed above when the full update ran)
            self._d1p = d1 if d1 is not None else (z - self._zp) * (1.0 / h1)
            self._d1 = None
        self._zp = z
        self._hp = h1
        self._n_meas = n + 1
        self._xl = self._x.tolist()


class SteadyKalman(_CAKalman):
    """Force-only CA filter with the constant DARE gain K∞ for the nominal period (per axis).

    Update: x⁻ = A(T) x, x = x⁻ + K∞ (z − x⁻_F), with T the real interval since the last update
    (the gain itself is the nominal-period one). ``gain`` is the 9×3 block gain matrix.
    """

    __slots__ = ("gain",)
    kind = "kalman_steady"

    def __init__(
        self,
        nominal_period_s: float,
        measurement_std: np.ndarray,
        jerk_psd: np.ndarray,
        P0: np.ndarray | None = None,
    ) -> None:
        super().__init__(nominal_period_s, measurement_std, jerk_psd, P0)
        g = np.zeros((9, 3))
        for a, (q, s) in enumerate(zip(self.jerk_psd, self.sigma, strict=True)):
            g[a::3, a] = dare_gain(self.nominal_period_s, q, s * s)[0]
        self.gain = g

    def update(self, z: np.ndarray) -> None:
        z, _ = check_measurement(z)
        if not self._init:
            self._initialise(z)
        else:
            T = self._tau if self._tau > 0.0 else self.nominal_period_s
            a, _q = self._transition(T)
            x = a @ self._x
            self._x = x + self.gain @ (z - x[:3])
            self._tau = 0.0
        self._xl = self._x.tolist()

    @property
    def P(self) -> np.ndarray:  # the steady filter carries no covariance
        raise AttributeError("the steady-state filter carries no covariance; use P0 (the DARE prior)")


def channel_arrays(cfg: Section, channel: str) -> tuple[np.ndarray, np.ndarray]:
    """(measurement sigma, jerk PSD) of one channel's section of the ``filter`` parameters."""
    ch = getattr(cfg, channel)
    return np.array(ch.measurement_std, dtype=np.float64), np.array(ch.jerk_psd, dtype=np.float64)


def _build_seed(cfg: Section, channel: str, rate_hz: float) -> SeedKalman:
    sigma, q = channel_arrays(cfg, channel)
    return SeedKalman(1.0 / rate_hz, sigma, q, getattr(cfg, channel).derivative_r_scale)


def _build_kalman(cfg: Section, channel: str, rate_hz: float) -> ForceKalman:
    return ForceKalman(1.0 / rate_hz, *channel_arrays(cfg, channel))


def _build_steady(cfg: Section, channel: str, rate_hz: float) -> SteadyKalman:
    return SteadyKalman(1.0 / rate_hz, *channel_arrays(cfg, channel))


# the three read the filter section's per-channel noise (filter.wrist_force, ...), no section of their own
register("filter", "seed_kalman", None, _build_seed, "SPEC §3.4: the seed's 9-state filter")
register("filter", "kalman", None, _build_kalman, "literature.md §3.3: force-only constant-acceleration filter")
register("filter", "kalman_steady", None, _build_steady, "its steady-state gain")
