"""Borrowed views (softarm.twin.borrow) are the same arrays without reference counting."""

from __future__ import annotations

import numba as nb
import numpy as np

from softarm.twin.borrow import borrow


@nb.njit(cache=False)
def _fill_through_views(a: np.ndarray, b: np.ndarray) -> float:
    """Write through a borrowed view and its slices, read back through another borrowed array."""
    v = borrow(a)
    w = v[2:5]
    for i in range(w.shape[0]):
        w[i] = 10.0 + i
    m = borrow(b)
    m[1, 2] = v[3]
    return v.sum() + m.sum()


@nb.njit(cache=False)
def _shape_and_strides(a: np.ndarray) -> tuple[int, int, int]:
    v = borrow(a)
    return v.shape[0], v.shape[1], v.strides[0]


def test_borrowed_views_write_the_owners_memory() -> None:
    a = np.zeros(6)
    b = np.zeros((2, 3))
    total = _fill_through_views(a, b)
    np.testing.assert_array_equal(a, [0.0, 0.0, 10.0, 11.0, 12.0, 0.0])
    assert b[1, 2] == 11.0 and b.sum() == 11.0
    assert total == 33.0 + 11.0


def test_borrowed_view_keeps_shape_and_strides() -> None:
    a = np.zeros((4, 7))
    assert _shape_and_strides(a) == (4, 7, 7 * 8)
    assert _shape_and_strides(a[::2]) == (2, 7, 2 * 7 * 8)


def test_owner_survives_many_borrowed_calls() -> None:
    """No reference is dropped for the borrowed views: the owner stays valid and unchanged by
    repeated calls (a missing count would free it under the caller)."""
    a = np.arange(6.0)
    b = np.zeros((2, 3))
    for _ in range(2000):
        _fill_through_views(a, b)
    np.testing.assert_array_equal(a, [0.0, 1.0, 10.0, 11.0, 12.0, 5.0])
    assert a.flags.owndata and a.base is None
