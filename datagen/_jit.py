"""The numba decorators of the compiled code."""

from numba import njit

# Fast-math without 'nnan'/'ninf', so non-finite states are still detected, and without
# 'reassoc': a vectorized reduction would then sum in an order that depends on the arrays'
# alignment in memory, and identical inputs could give results differing in the last bits.
FASTMATH = {"nsz", "arcp", "contract", "afn"}

kernel = njit(cache=True, fastmath=FASTMATH, error_model="numpy", nogil=True, inline="always")
"""Decorator for compiled hot-loop functions (cached on disk)."""

exact_kernel = njit(cache=True, error_model="numpy", nogil=True)
"""Decorator for compiled loops that must round as NumPy or scipy's compiled code does: no
fast-math, so no fused multiply-add and no reassociation; the same operations in the same
order give the same bits."""
