"""Sums of products of rows of two component-major arrays, in five numpy calls whatever the table.

The integrator's quaternion products, rotation matrices and rotated vectors are all tables of
signed products of one array's rows with another's. Gathering every term's operands at once
(one ``take`` per side), multiplying once and summing the terms with one reduction costs the
same few calls for a whole table, where a row-by-row product costs a call per term. Terms are
summed in table order (a reduction over the first axis adds its rows one after the other), so a
table gives the same bits as the same terms added left to right.

Big operands take the same terms row by row instead: the gathered copies would cost more memory
traffic than the calls they save. Both ways perform the same operations in the same order
(zero padding terms aside, which change no value), so which one runs never changes a result.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

Term = tuple[float, int, int]  # (coefficient, row of the left array, row of the right array)

# Operands with more elements than this per row take the row-by-row path.
GATHER_MAX = 2048


class Bilinear:
    """``out[o] = sum_t c_t * left[i_t] * right[j_t]`` over each output's terms ``(c, i, j)``.

    Coefficients are powers of two (or zero), so that scaling a product, or a sum of products,
    by one is exact: the row-by-row path forms each distinct product once and scales sums.
    Outputs with fewer terms than the longest are padded with zero terms of their own first
    operands (adding a zero product of finite values changes no value).
    """

    def __init__(self, outputs: Sequence[Sequence[Term]], trailing: int = 2) -> None:
        terms = max(len(o) for o in outputs)
        self.left = np.zeros((terms, len(outputs)), dtype=int)
        self.right = np.zeros((terms, len(outputs)), dtype=int)
        coefficients = np.zeros((terms, len(outputs)))
        for o, output in enumerate(outputs):
            # Padding terms read the output's first operands (rows the caller has filled).
            self.left[:, o], self.right[:, o] = output[0][1], output[0][2]
            for t, (c, i, j) in enumerate(output):
                assert c != 0.0 and float(np.frexp(abs(c))[0]) == 0.5, "a power of two"
                coefficients[t, o], self.left[t, o], self.right[t, o] = c, i, j
        self.coefficients = coefficients.reshape(*coefficients.shape, *([1] * trailing))
        self.count = len(outputs)
        self.rows = [_row_plan(output) for output in outputs]
        uses: dict[tuple[int, int], int] = {}
        for output in outputs:
            for _, i, j in output:
                uses[(i, j)] = uses.get((i, j), 0) + 1
        self.shared = {pair for pair, n in uses.items() if n > 1}

    def __call__(
        self, left: np.ndarray, right: np.ndarray, out: np.ndarray | None = None
    ) -> np.ndarray:
        """The outputs ``[count, ...]`` for operands ``[rows, ...]`` of the same trailing shape."""
        if left[0].size > GATHER_MAX:
            return self._by_rows(left, right, out)
        terms = right.take(self.right, axis=0)
        terms *= self.coefficients
        terms *= left.take(self.left, axis=0)
        return np.add.reduce(terms, axis=0, out=out)

    def _by_rows(self, left: np.ndarray, right: np.ndarray, out: np.ndarray | None) -> np.ndarray:
        if out is None:
            out = np.empty((self.count, *np.broadcast_shapes(left[0].shape, right[0].shape)))
        products: dict[tuple[int, int], np.ndarray] = {}

        def product(i: int, j: int) -> np.ndarray:
            if (i, j) not in products:
                products[(i, j)] = right[j] * left[i]
            return products[(i, j)]

        for o, (head, scale, tail) in enumerate(self.rows):
            target = out[o]
            (sign, i, j), rest = head[0], head[1:]
            if (i, j) not in self.shared:
                np.multiply(right[j], left[i], out=target)
                if sign < 0.0:
                    np.negative(target, out=target)
            elif sign < 0.0:
                np.negative(product(i, j), out=target)
            else:
                target[...] = product(i, j)
            for sign, i, j in rest:
                if sign < 0.0:
                    target -= product(i, j)
                else:
                    target += product(i, j)
            if scale != 1.0:
                target *= scale
            for c, i, j in tail:
                target += product(i, j) * c
        return out


def _row_plan(
    output: Sequence[Term],
) -> tuple[list[tuple[float, int, int]], float, list[Term]]:
    """An output's terms as a signed sum scaled once (the leading terms sharing the first
    term's magnitude) and the terms after it: the same sum as the terms one by one, because a
    power-of-two scale commutes with rounding."""
    magnitude = abs(output[0][0])
    head = []
    for c, i, j in output:
        if abs(c) != magnitude:
            break
        head.append((1.0 if c > 0.0 else -1.0, i, j))
    return head, magnitude, list(output[len(head) :])


_CROSS_A = np.array([1, 2, 0, 2, 0, 1])
_CROSS_B = np.array([2, 0, 1, 1, 2, 0])


def cross(a: np.ndarray, b: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """Cross product of component-major vectors ``[3, ...]`` (the same bits as rotations.cross)."""
    if a[0].size > GATHER_MAX:
        if out is None:
            out = np.empty((3, *np.broadcast_shapes(a[0].shape, b[0].shape)))
        for i in range(3):
            j, k = (i + 1) % 3, (i + 2) % 3
            np.multiply(a[j], b[k], out=out[i])
            out[i] -= a[k] * b[j]
        return out
    t = a.take(_CROSS_A, axis=0)
    t *= b.take(_CROSS_B, axis=0)
    return np.subtract(t[:3], t[3:], out=out)


def cross_terms(sign: float, a: int, b: int) -> list[list[Term]]:
    """The terms of ``sign * (x x y)`` for vectors at rows ``a..a+2`` (left) and ``b..b+2``
    (right), per output component."""
    return [
        [(sign, a + (i + 1) % 3, b + (i + 2) % 3), (-sign, a + (i + 2) % 3, b + (i + 1) % 3)]
        for i in range(3)
    ]
