"""The fast paths of rths's FMI export layer (:mod:`rths.fmi.bridge`) for the lane slaves.

Two optional protocols, tried in this order for an ``fmi2SetReal``/
``fmi2GetReal`` call naming consecutive value references ``vr_first …
vr_first + n - 1``:

1. ``fmi_real_store()`` -> ``(store, settable_end, readable_end)`` or None,
   asked once per Python instance (after construction and every reset):
   ``store`` exports a writable, C-contiguous buffer of doubles indexed by
   value reference (it must stay the instance's store for its life: the
   bridge holds the buffer), and for each value reference the two tables give
   the end of the run starting there that ``fmi2SetReal`` (resp.
   ``fmi2GetReal``) may copy directly (0: none). A range inside one run is
   one ``memcpy`` in C: no Python runs.
2. ``set_real_buffer(vr_first, n, values)`` / ``get_real_buffer(vr_first, n,
   out)``: called with a memoryview (format ``"d"``, no copy) of the caller's
   array; True when handled, False to decline.

Otherwise the bridge takes pythonfmu's list protocol (``set_real``/
``get_real``), whose checked per-value path keeps every rule (fixed
parameters, outputs that cannot be set, unknown references).

:class:`RealBuffers` works over :class:`lanes_support.LaneSlave`'s flat store
(and :class:`single_support.SingleSlave`'s)
(``_store``, ``_input_end``, ``_stored_end``): it accepts exactly the ranges
``LaneSlave.set_real``/``get_real`` take as one slice, so both paths give the
same values bit for bit (``fmi_real_store`` exposes exactly those ranges:
inputs for set; inputs, parameters and stored outputs for get; never the
computed outputs, whose getters run Python). The memoryviews are valid during the call only (the
bridge releases any the slave keeps).

To adopt: ``class LaneSlave(RealBuffers, fs.RthsSlave)`` and bundle this file
next to ``lanes_support.py`` (:func:`rths.fmi.bridge.with_bridge` does the
equivalent, ``lane_buffers=True``, for FMUs built before).
"""

from __future__ import annotations

from array import array


def runs(kinds, accept) -> list[int]:
    """For each value reference, the end of the run of variables ``accept`` takes that
    starts there (0 where it takes none): a range [lo, hi) is one run iff hi <= end[lo]."""
    n = len(kinds)
    end = [0] * n
    stop = n
    for vr in range(n - 1, -1, -1):
        if not accept(kinds[vr]):
            stop = vr
            end[vr] = 0
        else:
            end[vr] = stop
    return end


class RealBuffers:
    """``set_real_buffer``/``get_real_buffer`` over a :class:`LaneSlave` store."""

    def _store_view(self):
        # a memoryview of the numpy store (compiled kernels), built once: slice
        # assignment between two "d" memoryviews is one memcpy
        store = self._store
        if getattr(self, "_buffer_owner", None) is not store:
            self._buffer_view = memoryview(store) if not isinstance(store, list) else None
            self._buffer_owner = store
        return self._buffer_view

    def fmi_real_store(self):
        """``(store, settable_end, readable_end)`` for the bridge's direct copies,
        or None when the store is a list (pure-Python kernels: no buffer)."""
        store = self._store
        if isinstance(store, list):
            return None
        settable = self._input_end
        lo, hi = getattr(self, "_restart_lo", -1), getattr(self, "_restart_hi", -1)
        if 0 <= lo < hi:
            # restart_<l> must go through Python (set_real_buffer), which notes that a
            # restart is pending: a direct copy would leave the lane unrestarted
            settable = list(settable)
            for vr in range(len(settable)):
                if lo <= vr < hi:
                    settable[vr] = 0
                elif vr < lo < settable[vr]:
                    settable[vr] = lo
        return store, settable, self._stored_end

    def set_real_buffer(self, vr_first: int, n: int, values: memoryview) -> bool:
        """Set the inputs ``vr_first … vr_first + n - 1`` from ``values`` (n doubles).

        Returns False (nothing set) unless the whole range is inputs.
        """
        hi = vr_first + n
        if 0 <= vr_first < len(self._kinds) and hi <= self._input_end[vr_first]:
            view = self._store_view()
            if view is None:
                self._store[vr_first:hi] = values  # list store: floats, one by one
            else:
                view[vr_first:hi] = values
            if vr_first < getattr(self, "_restart_hi", -1) and hi > self._restart_lo:
                self._restart_pending = True  # as LaneSlave.set_real
            return True
        return False

    def get_real_buffer(self, vr_first: int, n: int, out: memoryview) -> bool:
        """Copy the stored values ``vr_first … vr_first + n - 1`` into ``out``.

        Returns False (nothing written) unless the whole range is stored
        (inputs, parameters, stored outputs; computed outputs decline).
        """
        hi = vr_first + n
        if 0 <= vr_first < len(self._kinds) and hi <= self._stored_end[vr_first]:
            view = self._store_view()
            out[:] = array("d", self._store[vr_first:hi]) if view is None else view[vr_first:hi]
            return True
        return False
