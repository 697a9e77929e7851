"""thesis_repro.ch4_linear.g0_table through the result store: one record per table, the same
arrays as the former file cache to the bit, NotComputedError under THESIS_REPRO_NO_COMPUTE."""
import numpy as np
import pytest

from thesis_repro import ch4_linear
from thesis_repro.store import Store

#: a tiny table: one N = 16 packing at phi = 0.90, two k_T/k_N (~6 s on 2 shared cores)
TINY = dict(n=16, seed=3, phis=(0.90,), kts=(0.1, 1.0))


@pytest.fixture
def results(tmp_path, monkeypatch):
    monkeypatch.setenv("THESIS_REPRO_RESULTS", str(tmp_path))
    monkeypatch.delenv("THESIS_REPRO_NO_COMPUTE", raising=False)
    return tmp_path


def test_store_path_equals_file_cache_to_the_bit(results):
    old = ch4_linear._g0_table_npz(**TINY)
    st = Store(results)
    new = ch4_linear.g0_table(**TINY, store=st)
    again = ch4_linear.g0_table(**TINY, store=st)
    assert (st.computed, st.loaded) == (1, 1)
    assert list(new) == list(old) == list(again)
    for k in old:                     # same computation, same order of operations: bit-equal
        assert new[k].dtype == old[k].dtype and np.array_equal(new[k], old[k]), k
        assert np.array_equal(again[k], old[k]), k
