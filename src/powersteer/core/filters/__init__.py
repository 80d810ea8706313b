"""Force-signal filters of the control core (SPEC §3.4): one streaming filter per 3-vector channel.

Every filter has ``predict(dt)``, ``update(z)``, ``value``, ``reset(z0)``; ``run_batch`` runs the
same streaming code over a recorded signal; ``make_filter`` builds one from the configuration
(the filter registered as ``filter.kind``, :mod:`powersteer.core.registry`).

Adding a filter: one module here with its parameter class (if it has parameters), the filter (a
:class:`StreamFilter`), a ``build(filter_params, channel, sensor_rate_hz)`` and ``register("filter", name,
params_cls, build)``; the package imports every module of its folder
(:func:`powersteer.core.registry.load_package`).
"""

# isort: off
# the built-in filters, each module registering its kinds; this order is the registry's (and the bench's)
from powersteer.core.filters import simple  # noqa: F401 - "none"
from powersteer.core.filters import kalman  # noqa: F401 - "seed_kalman", "kalman", "kalman_steady"
from powersteer.core.filters import butterworth  # noqa: F401 - "butterworth"
from powersteer.core.filters import one_euro  # noqa: F401 - "one_euro"
from powersteer.core.filters import butter_kalman  # noqa: F401 - "butter_kalman"
from powersteer.core.filters import scheduled  # noqa: F401 - "scheduled"
# isort: on
from powersteer.core import registry as _registry

# any other filter module in this folder registers itself by being there (name order, after the built-ins)
_registry.load_package(__name__, __path__)
from powersteer.core.filters.base import StreamFilter, check_measurement, check_period, run_batch
from powersteer.core.filters.butterworth import ButterworthFilter, ButterworthParams, butterworth_sos
from powersteer.core.filters.factory import CHANNELS, KINDS, FilterParams, make_filter, white_noise_gain
from powersteer.core.filters.kalman import (
    ForceKalman,
    KalmanChannelParams,
    SeedKalman,
    SteadyKalman,
    ca_transition,
    ca_transition9,
    dare_gain,
    fd_measurement_cov,
    fd_measurement_weights,
    white_jerk_q,
    white_jerk_q9,
)
from powersteer.core.filters.one_euro import OneEuro, OneEuroParams
from powersteer.core.filters.scheduled import ScheduledChannelParams, ScheduledLead, ScheduledParams
from powersteer.core.filters.simple import PassThrough, Series

__all__ = [
    "StreamFilter",
    "run_batch",
    "check_measurement",
    "check_period",
    "make_filter",
    "FilterParams",
    "KalmanChannelParams",
    "ButterworthParams",
    "OneEuroParams",
    "ScheduledChannelParams",
    "ScheduledParams",
    "CHANNELS",
    "KINDS",
    "SeedKalman",
    "ForceKalman",
    "SteadyKalman",
    "ButterworthFilter",
    "OneEuro",
    "ScheduledLead",
    "PassThrough",
    "Series",
    "butterworth_sos",
    "white_noise_gain",
    "ca_transition",
    "ca_transition9",
    "white_jerk_q",
    "white_jerk_q9",
    "fd_measurement_weights",
    "fd_measurement_cov",
    "dare_gain",
]
