"""Easing interpolations (Robert Penner's equations as in Blender's ``blenlib/intern/easing.cc``)
and the AUTO easing rule."""

from __future__ import annotations

import numpy as np

from ..errors import FCurveError
from .codes import (
    _AUTO_EASE_OUT,
    AUTO,
    BACK,
    BOUNCE,
    CIRC,
    CUBIC,
    EASE_IN,
    EASE_IN_OUT,
    EASE_OUT,
    ELASTIC,
    EXPO,
    QUAD,
    QUART,
    QUINT,
    SINE,
)
from .keys import FCurveKeys


def _elastic_blend(time, change, duration, amplitude, s, f):
    t = np.abs(s)
    with np.errstate(divide="ignore", invalid="ignore"):
        f = np.where(amplitude != 0, f * amplitude / np.abs(change), 0.0)
        near = np.abs(time * duration) < t
        lam = np.abs(time * duration) / t
        f = np.where(near, f * lam + (1.0 - lam), f)
    return np.where(change != 0, f, 1.0)


def _elastic(mode, time, begin, change, duration, amplitude, period):
    """Blender's elastic ease in / out / in-out (``mode`` 1, 2, 3)."""
    tau = 2.0 * np.pi
    with np.errstate(divide="ignore", invalid="ignore"):
        if mode == EASE_IN_OUT:
            tt = time / (duration / 2.0)
            end = tt == 2.0
            tt = tt - 1.0
            period = np.where(period != 0, period, duration * (0.3 * 1.5))
        else:
            tt = time / duration
            end = tt == 1.0
            tt = tt - 1.0 if mode == EASE_IN else -tt
            period = np.where(period != 0, period, duration * 0.3)
        low = (amplitude == 0) | (amplitude < np.abs(change))
        s_low = period / 4.0
        ratio = np.clip(change / np.where(amplitude != 0, amplitude, 1.0), -1.0, 1.0)
        s = np.where(low, s_low, period / tau * np.arcsin(ratio))
        f = np.where(low, _elastic_blend(tt, change, duration, amplitude, s_low, 1.0), 1.0)
        amp = np.where(low, change, amplitude)

        def wave(t):
            return amp * np.power(2.0, 10.0 * t) * np.sin((t * duration - s) * tau / period)

        if mode == EASE_IN:
            val = -f * wave(tt) + begin
        elif mode == EASE_OUT:
            val = f * wave(tt) + change + begin
        else:
            val = np.where(
                tt < 0, -0.5 * f * wave(tt) + begin, 0.5 * f * wave(-tt) + change + begin
            )
    val = np.where(end, begin + change, val)
    return np.where(time == 0, begin, val)


def _bounce_out(t, b, c, d):
    t = t / d
    k = 7.5625
    return np.select(
        [t < 1 / 2.75, t < 2 / 2.75, t < 2.5 / 2.75],
        [
            c * (k * t * t) + b,
            c * (k * (t - 1.5 / 2.75) ** 2 + 0.75) + b,
            c * (k * (t - 2.25 / 2.75) ** 2 + 0.9375) + b,
        ],
        c * (k * (t - 2.625 / 2.75) ** 2 + 0.984375) + b,
    )


def _bounce_in(t, b, c, d):
    return c - _bounce_out(d - t, 0.0, c, d) + b


_POW_MIN = 0.0009765625
_POW_SCALE = 1.0 / (1.0 - 0.0009765625)


def _expo_in(t, b, c, d):
    return np.where(t == 0, b, c * (np.power(2.0, 10 * (t / d - 1)) - _POW_MIN) * _POW_SCALE + b)


def _expo_out(t, b, c, d):
    return np.where(t == 0, b, c * (1 - (np.power(2.0, -10 * t / d) - _POW_MIN) * _POW_SCALE) + b)


def _ease(ipo: int, mode: int, t, b, c, d, back, amp, per):
    """One easing interpolation (type ``ipo``, resolved mode 1/2/3) evaluated on arrays."""
    if ipo == BACK:
        s = back
        if mode == EASE_IN:
            x = t / d
            return c * x * x * ((s + 1) * x - s) + b
        if mode == EASE_OUT:
            x = t / d - 1
            return c * (x * x * ((s + 1) * x + s) + 1) + b
        s = s * 1.525
        x = t / (d / 2)
        y = x - 2.0
        return np.where(
            x < 1,
            c / 2 * (x * x * ((s + 1) * x - s)) + b,
            c / 2 * (y * y * ((s + 1) * y + s) + 2) + b,
        )
    if ipo == BOUNCE:
        if mode == EASE_IN:
            return _bounce_in(t, b, c, d)
        if mode == EASE_OUT:
            return _bounce_out(t, b, c, d)
        return np.where(
            t < d / 2,
            _bounce_in(t * 2, 0.0, c, d) * 0.5 + b,
            _bounce_out(t * 2 - d, 0.0, c, d) * 0.5 + c * 0.5 + b,
        )
    if ipo == CIRC:
        with np.errstate(invalid="ignore"):
            if mode == EASE_IN:
                x = t / d
                return -c * (np.sqrt(1 - x * x) - 1) + b
            if mode == EASE_OUT:
                x = t / d - 1
                return c * np.sqrt(1 - x * x) + b
            x = t / (d / 2)
            y = x - 2.0
            return np.where(
                x < 1, -c / 2 * (np.sqrt(1 - x * x) - 1) + b, c / 2 * (np.sqrt(1 - y * y) + 1) + b
            )
    if ipo in (CUBIC, QUART, QUINT):
        power = {CUBIC: 3, QUART: 4, QUINT: 5}[ipo]
        sign = -1.0 if ipo == QUART else 1.0  # quart "out" is 1 - (t-1)^4, the others 1 + (t-1)^n
        if mode == EASE_IN:
            return c * (t / d) ** power + b
        if mode == EASE_OUT:
            return c * (sign * (t / d - 1) ** power + 1) + b
        x = t / (d / 2)
        return np.where(x < 1, c / 2 * x**power + b, c / 2 * (sign * (x - 2) ** power + 2) + b)
    if ipo == ELASTIC:
        return _elastic(mode, t, b, c, d, amp, per)
    if ipo == EXPO:
        if mode == EASE_IN:
            return _expo_in(t, b, c, d)
        if mode == EASE_OUT:
            return _expo_out(t, b, c, d)
        dh = d / 2.0
        ch = c / 2.0
        return np.where(t <= dh, _expo_in(t, b, ch, dh), _expo_out(t - dh, b + ch, ch, dh))
    if ipo == QUAD:
        x = t / d
        if mode == EASE_IN:
            return c * x * x + b
        if mode == EASE_OUT:
            return -c * x * (x - 2) + b
        x = t / (d / 2)
        y = x - 1.0
        return np.where(x < 1, c / 2 * x * x + b, -c / 2 * (y * (y - 2) - 1) + b)
    if ipo == SINE:
        if mode == EASE_IN:
            return -c * np.cos(t / d * (np.pi / 2)) + c + b
        if mode == EASE_OUT:
            return c * np.sin(t / d * (np.pi / 2)) + b
        return -c / 2 * (np.cos(np.pi * t / d) - 1) + b
    raise FCurveError(f"not an easing interpolation: {ipo}")


def _resolve_easing(ipo: np.ndarray, easing: np.ndarray) -> np.ndarray:
    """Blender's AUTO easing: ease out for Back/Bounce/Elastic, ease in for the others."""
    auto = np.where(np.isin(ipo, _AUTO_EASE_OUT), EASE_OUT, EASE_IN)
    return np.where(easing == AUTO, auto, easing)


def _eval_easing(keys: FCurveKeys, seg: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Easing interpolation of segments ``seg`` at frames ``f`` (inside each segment)."""
    out = np.empty(f.shape)
    ipo = keys.interpolation[seg]
    mode = _resolve_easing(ipo, keys.easing[seg])
    b = keys.co[seg, 1]
    c = keys.co[seg + 1, 1] - b
    d = keys.co[seg + 1, 0] - keys.co[seg, 0]
    t = f - keys.co[seg, 0]
    for kind in np.unique(ipo):
        for m in (EASE_IN, EASE_OUT, EASE_IN_OUT):
            sel = (ipo == kind) & (mode == m)
            if sel.any():
                out[sel] = _ease(
                    int(kind),
                    m,
                    t[sel],
                    b[sel],
                    c[sel],
                    d[sel],
                    keys.back[seg][sel],
                    keys.amplitude[seg][sel],
                    keys.period[seg][sel],
                )
    return out
