"""Events.coerce: any (x, y, t, p) becomes a contract chunk, copying only what needs it."""

import numpy as np

from dataset.events import Events


def test_coerce_converts_dtypes_and_layout():
    x = np.arange(10, dtype=np.int32)[::2]
    ev = Events.coerce((x, [1, 2, 3, 4, 5], np.arange(5), np.array([1, 0, 1, 0, 1], np.int8)))
    assert [a.dtype for a in ev] == [np.uint16, np.uint16, np.int64, np.uint8]
    assert all(a.flags.c_contiguous for a in ev)
    assert ev.x.tolist() == [0, 2, 4, 6, 8] and ev.y.tolist() == [1, 2, 3, 4, 5]


def test_coerce_keeps_contract_arrays_without_copy():
    n = 1000
    ev = Events.from_arrays(np.zeros(n), np.zeros(n), np.arange(n), np.ones(n))
    same = Events.coerce(ev)
    assert all(np.shares_memory(a, b) for a, b in zip(ev, same))
    assert len(same) == n
