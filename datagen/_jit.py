"""The one numba decorator of the hot code."""

from numba import njit

# Fast-math without 'nnan'/'ninf', so non-finite states are still detected.
FASTMATH = {"nsz", "arcp", "contract", "afn", "reassoc"}

kernel = njit(cache=True, fastmath=FASTMATH, error_model="numpy", nogil=True, inline="always")
"""Decorator for compiled hot-loop functions (cached on disk)."""
