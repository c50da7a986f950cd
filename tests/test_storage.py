"""Storage: atomic writes never leave partial files, loads never unpickle, random states resume."""

import json

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import pisrl.storage
from pisrl.experiments import storage


def test_atomic_write_replaces_whole_file_and_leaves_no_temporaries(tmp_path):
    path = tmp_path / "sub" / "result.json"
    storage.atomic_write_json(path, {"a": 1})
    storage.atomic_write_json(path, {"a": np.int64(2), "b": np.arange(3)})
    assert json.loads(path.read_text()) == {"a": 2, "b": [0, 1, 2]}
    assert [p.name for p in path.parent.iterdir()] == ["result.json"]
    assert path.stat().st_mode & 0o444 == 0o444 & ~pisrl.storage._UMASK  # readable as umask allows


def test_failed_write_keeps_the_old_content(tmp_path):
    path = tmp_path / "x.npz"
    storage.atomic_write_npz(path, {"x": np.arange(4)})
    with pytest.raises(TypeError, match="dtype object"):
        storage.atomic_write_npz(path, {"x": np.array([None, 1], dtype=object)})
    np.testing.assert_array_equal(storage.load_npz(path)["x"], np.arange(4))
    assert len(list(tmp_path.iterdir())) == 1


def test_npz_bytes_are_deterministic():
    arrays = {"a": np.linspace(0, 1, 7), "b": np.array([True, False])}
    assert storage.npz_bytes(arrays) == storage.npz_bytes(dict(arrays))


def test_damaged_or_foreign_npz_gives_a_clear_error(tmp_path):
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip file")
    with pytest.raises(ValueError, match="bad.npz is not a readable case base"):
        storage.load_npz(bad, what="case base")
    good = tmp_path / "good.npz"
    storage.atomic_write_npz(good, {"x": np.zeros(2)})
    with pytest.raises(ValueError, match=r"lacks the arrays \['states'\]"):
        storage.load_npz(good, required=["x", "states"])


def test_pickled_arrays_are_refused(tmp_path):
    path = tmp_path / "obj.npz"
    np.savez(path, x=np.array([{"a": 1}], dtype=object))
    with pytest.raises(ValueError, match="not a readable"):
        storage.load_npz(path)


@given(st.integers(0, 2**64 - 1), st.integers(0, 50))
def test_a_restored_generator_continues_the_same_stream(seed, skip):
    rng = np.random.default_rng(seed)
    rng.standard_normal(skip)
    state = json.loads(json.dumps(storage.generator_state(rng)))
    expected = rng.standard_normal(5)
    np.testing.assert_array_equal(storage.restore_generator(state).standard_normal(5), expected)


@pytest.mark.parametrize("seed", [-1, 1.5, True, "3"])
def test_bad_seeds_are_rejected(seed):
    with pytest.raises(ValueError, match="seed must be a non-negative integer"):
        storage.check_seed(seed)


def test_manifest_records_provenance():
    m = storage.manifest(config={"theta": 0.5}, seeds=[1, 2], wall_time_s=1.23456, command="x")
    assert m["config"] == {"theta": 0.5}
    assert m["wall_time_s"] == 1.235
    assert {"numpy", "python"} <= set(m["versions"])
    assert len(m["code_version"]) == 16
