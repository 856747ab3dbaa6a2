"""The cache of traced programs (``jumpjax.runs.program_cache``): a loaded program computes what
the traced one does, a bad entry is traced again, and what the trace depends on is in the key."""

import os
import pickle

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jumpjax.runs import program_cache

pytestmark = pytest.mark.cpu_seconds(120)  # scheduling only (conftest.py)


def _fn(tree, scale):
    """A small program with pytrees in and out, so that their structure has to survive the trip."""
    return dict(total=jnp.sum(tree["a"]) * scale + jnp.sum(tree["b"][0]), doubled=(tree["a"] * 2.0,))


def _args():
    return (dict(a=jnp.arange(6.0).reshape(2, 3), b=(jnp.ones(4), jnp.zeros(()))), jnp.float64(3.0))


def _expected():
    return dict(total=15.0 * 3.0 + 4.0, doubled=(2.0 * np.arange(6.0).reshape(2, 3),))


def _check(out):
    expected = _expected()
    assert float(out["total"]) == expected["total"]
    np.testing.assert_array_equal(np.asarray(out["doubled"][0]), expected["doubled"][0])


def test_off_compiles_as_jit_and_writes_nothing(tmp_path):
    assert program_cache.directory() is None  # off unless a caller turns it on
    program, loaded = program_cache.load_or_compile("small", "k", _fn, _args())
    assert not loaded
    _check(program(*_args()))


def test_a_stored_program_is_loaded_and_computes_the_same(tmp_path):
    with program_cache.enabled(str(tmp_path / "programs")) as where:
        first, loaded_first = program_cache.load_or_compile("small", "k", _fn, _args())
        files = os.listdir(where)
        second, loaded_second = program_cache.load_or_compile("small", "k", _fn, _args())
    assert program_cache.directory() is None  # the block put it back
    assert (loaded_first, loaded_second) == (False, True)
    assert len(files) == 1 and files[0].startswith("small-") and files[0].endswith(program_cache.SUFFIX)
    _check(first(*_args()))
    _check(second(*_args()))


@pytest.mark.filterwarnings("ignore:Some donated buffers were not usable")  # b is not an output's shape
def test_the_first_argument_is_donated_when_asked(tmp_path):
    with program_cache.enabled(str(tmp_path / "programs")):
        program_cache.load_or_compile("donate", "k", _fn, _args(), donate_first=True)
        program, loaded = program_cache.load_or_compile("donate", "k", _fn, _args(), donate_first=True)
    assert loaded
    tree, scale = _args()
    _check(program(tree, scale))
    assert tree["a"].is_deleted() and not scale.is_deleted()


def test_a_corrupt_entry_is_reported_removed_and_traced_again(tmp_path):
    with program_cache.enabled(str(tmp_path / "programs")) as where:
        program_cache.load_or_compile("small", "k", _fn, _args())
        (path,) = [os.path.join(where, f) for f in os.listdir(where)]
        with open(path, "wb") as f:
            f.write(b"not a program")
        with pytest.warns(UserWarning, match="could not load .*tracing it again"):
            program, loaded = program_cache.load_or_compile("small", "k", _fn, _args())
        assert not loaded
        _check(program(*_args()))
        with open(path, "rb") as f:  # replaced by a good entry
            assert pickle.load(f)[0] == jax.tree.structure(_args())
        assert program_cache.load_or_compile("small", "k", _fn, _args())[1]


def test_an_entry_for_other_inputs_under_the_same_key_is_not_used(tmp_path):
    """The caller's key should name the shapes; if it does not, the entry's own check refuses it."""
    with program_cache.enabled(str(tmp_path / "programs")):
        program_cache.load_or_compile("small", "k", _fn, _args())
        other = (dict(a=jnp.arange(8.0).reshape(2, 4), b=(jnp.ones(4), jnp.zeros(()))), jnp.float64(3.0))
        with pytest.warns(UserWarning, match="input shapes are not these"):
            program, loaded = program_cache.load_or_compile("small", "k", _fn, other)
        assert not loaded and float(program(*other)["total"]) == 28.0 * 3.0 + 4.0
        other_tree = (dict(a=jnp.arange(6.0).reshape(2, 3), c=(jnp.ones(4), jnp.zeros(()))), jnp.float64(3.0))
        with pytest.warns(UserWarning, match="inputs are not these"):
            program_cache.load_or_compile("small", "k", lambda t, s: _fn(dict(a=t["a"], b=t["c"]), s), other_tree)


def test_the_key_holds_the_name_the_callers_key_and_what_the_trace_depends_on(tmp_path, monkeypatch):
    with program_cache.enabled(str(tmp_path)):
        base = program_cache.entry_path("chunk", ("cfg", 1))
        assert program_cache.entry_path("chunk", ("cfg", 1)) == base
        assert program_cache.entry_path("evaluate", ("cfg", 1)) != base
        assert program_cache.entry_path("chunk", ("cfg", 2)) != base
        monkeypatch.setenv("XLA_FLAGS", "--xla_cpu_enable_fast_math=false")
        flags = program_cache.entry_path("chunk", ("cfg", 1))
        monkeypatch.setenv("JUMPJAX_IK_KERNEL", "xla")
        kernel = program_cache.entry_path("chunk", ("cfg", 1))
        monkeypatch.setenv("JUMPJAX_CACHE_DIR", str(tmp_path / "elsewhere"))  # where, not what
        assert program_cache.entry_path("chunk", ("cfg", 1)) == kernel
        monkeypatch.setattr(program_cache, "_source_fingerprint", lambda: "edited source")
        source = program_cache.entry_path("chunk", ("cfg", 1))
        monkeypatch.setattr(program_cache, "_package_versions", lambda: (("jax", "0.0.1"),))
        versions = program_cache.entry_path("chunk", ("cfg", 1))
        with jax.default_matmul_precision("highest"):
            config = program_cache.entry_path("chunk", ("cfg", 1))
    assert len({base, flags, kernel, source, versions, config}) == 6
    assert program_cache.entry_path("chunk", ("cfg", 1)) is None  # off again


def test_only_the_most_recently_used_entries_are_kept(tmp_path, monkeypatch):
    assert program_cache.KEEP == 16  # a user's cache: 16 configurations (tiny's chunk is 0.4 MB)
    monkeypatch.setattr(program_cache, "KEEP", 2)
    with program_cache.enabled(str(tmp_path / "programs")) as where:
        for key in ("k1", "k2", "k3"):
            program_cache.load_or_compile("small", key, _fn, _args())
            os.utime(program_cache.entry_path("small", key), (1e9 + len(os.listdir(where)),) * 2)
        kept = sorted(os.listdir(where))
        assert kept == sorted(os.path.basename(program_cache.entry_path("small", k)) for k in ("k2", "k3"))


def test_a_program_that_cannot_be_stored_still_runs(tmp_path, monkeypatch):
    def refuse(*args, **kwargs):
        raise ImportError("no flatbuffers")

    monkeypatch.setattr(program_cache.pickle, "dumps", refuse)
    with program_cache.enabled(str(tmp_path / "programs")) as where:
        with pytest.warns(UserWarning, match="cannot be stored"):
            program, loaded = program_cache.load_or_compile("small", "k", _fn, _args())
        assert not loaded and os.listdir(where) == []
    _check(program(*_args()))


def _state_like():
    return dict(params=(jnp.zeros((3, 4), jnp.float32), jnp.zeros((), jnp.int32)), buffer=jnp.zeros((7,), jnp.float64))


def _as_shapes(tree):
    return jax.tree.structure(tree), [(tuple(x.shape), str(x.dtype)) for x in jax.tree.leaves(tree)]


def test_shapes_are_traced_once_then_read_back(tmp_path):
    """``shapes``: with the cache off, the trace's shapes; on, a miss traces and stores, a hit reads
    the same tree, shapes and dtypes back without tracing; ``forget`` drops the entry."""
    calls = []

    def trace():
        calls.append(1)
        return jax.eval_shape(_state_like)

    off, loaded = program_cache.shapes("state", "k", trace)
    assert not loaded and _as_shapes(off) == _as_shapes(_state_like()) and len(calls) == 1
    with program_cache.enabled(str(tmp_path)) as where:
        first, loaded = program_cache.shapes("state", "k", trace)
        assert not loaded and len(calls) == 2 and len(os.listdir(where)) == 1
        again, loaded = program_cache.shapes("state", "k", trace)
        assert loaded and len(calls) == 2
        assert _as_shapes(again) == _as_shapes(first) == _as_shapes(_state_like())
        assert all(isinstance(x, jax.ShapeDtypeStruct) for x in jax.tree.leaves(again))
        _, loaded = program_cache.shapes("state", "other key", trace)
        assert not loaded and len(calls) == 3
        program_cache.forget("state", "k")
        _, loaded = program_cache.shapes("state", "k", trace)
        assert not loaded and len(calls) == 4


def test_an_unreadable_shapes_entry_is_traced_again(tmp_path):
    with program_cache.enabled(str(tmp_path)):
        program_cache.shapes("state", "k", lambda: jax.eval_shape(_state_like))
        path = program_cache.entry_path("state", "k")
        with open(path, "wb") as f:
            f.write(b"not a pickle")
        with pytest.warns(UserWarning, match="could not load"):
            shapes, loaded = program_cache.shapes("state", "k", lambda: jax.eval_shape(_state_like))
        assert not loaded and _as_shapes(shapes) == _as_shapes(_state_like())
        assert program_cache.shapes("state", "k", lambda: 1 / 0)[1]  # stored again, and read back
