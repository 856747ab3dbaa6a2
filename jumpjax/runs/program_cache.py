"""The training chunk's traced program kept on disk, so that a warm run skips tracing it.

JAX's persistent compilation cache (``xla_cache``) keys a program by its lowered module, so a new
process must trace the Python and lower it before the cache can find the executable: about 5 s of
a warm GPU start, most of it MJX's step, and 7-10 s on 2 CPU cores. This cache keeps the traced
program itself, exported as StableHLO (``jax.export``), keyed by what the trace is made of:

- the caller's key (the static configuration, the shapes, dtypes and structure of the inputs);
- every file of the installed ``jumpjax`` package (its source and the robot's assets);
- the versions of the packages whose code is traced (every jax* and mujoco* distribution, flax,
  optax, chex, numpy, ml_dtypes);
- JAX's configuration, ``XLA_FLAGS``, the ``JUMPJAX_*`` environment and the devices.

A hit deserializes the module and compiles it, which the persistent XLA cache then serves; a miss
traces, exports and stores it, then compiles the exported module, so that the first and every
later run execute the same program. An entry that cannot be read is reported, removed and traced
again; a program that cannot be exported is compiled as ``jax.jit`` would.

Only the chunk's program is kept. The initial state's *shapes* are kept too (``shapes``), so that a
warm run compiles the chunk for them while the state itself is traced and built in a thread. On
XLA:CPU (jaxlib 0.9.2) a process that loaded *two* programs this way (the chunk and an evaluation)
crashed at their first call, in either order, while one loaded program beside traced ones runs
correctly (BENCHMARKS.md, "A cache of the chunk's traced program").
Code that changes what is traced without changing any of the above (a test that monkeypatches a
module constant, a script that edits the library at run time) must not use it, so it is off unless
a caller turns it on for a block: ``train.py`` does, in ``<XLA cache>/programs``.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import importlib.metadata
import os
import pathlib
import pickle
import tempfile
import warnings

import jax

_DIR: str | None = None
KEEP = 16  # entries kept (the least recently used go first); tiny's chunk is 0.4 MB
SUFFIX = ".jaxprog"
_PACKAGES = ("flax", "optax", "chex", "numpy", "ml-dtypes")  # besides every jax* and mujoco* distribution
# custom calls that jax.export does not vouch for but that a chunk may hold (the numeric IK as a
# Pallas kernel on a GPU); an entry is read back only by the same jax, jaxlib and devices
_CUSTOM_CALLS = ("__gpu$xla.gpu.triton", "triton_kernel_call")


def directory() -> str | None:
    """The directory in use, or None when the cache is off."""
    return _DIR


@contextlib.contextmanager
def enabled(path: str | None):
    """The cache on in ``path`` for the block (``None``: off), as it was afterwards."""
    global _DIR
    before = _DIR
    _DIR = None if path is None else os.path.abspath(path)
    if _DIR is not None:
        os.makedirs(_DIR, exist_ok=True)
    try:
        yield _DIR
    finally:
        _DIR = before


@functools.cache
def _source_fingerprint() -> str:
    """A hash of every file of the installed jumpjax package, by relative path and content."""
    import jumpjax

    root, digest = pathlib.Path(jumpjax.__file__).parent, hashlib.sha256()
    for path in sorted(p for p in root.rglob("*") if p.is_file() and "__pycache__" not in p.parts):
        digest.update(str(path.relative_to(root)).encode() + b"\0" + path.read_bytes() + b"\0")
    return digest.hexdigest()


@functools.cache
def _package_versions() -> tuple:
    found = set()
    for dist in importlib.metadata.distributions():
        name = (dist.metadata["Name"] or "").lower().replace("_", "-")
        if name.startswith(("jax", "mujoco")) or name in _PACKAGES:
            found.add((name, dist.version))
    return tuple(sorted(found))


def fingerprint() -> str:
    """What every entry depends on besides its caller's key (the module's docstring)."""
    config = sorted((k, repr(v)) for k, v in jax.config.values.items() if "cache" not in k)
    env = sorted((k, v) for k, v in os.environ.items()
                 if (k.startswith("JUMPJAX_") and k != "JUMPJAX_CACHE_DIR") or k == "XLA_FLAGS")
    devices = [(d.platform, d.device_kind, d.id, d.process_index) for d in jax.devices()]
    platform = jax.devices()[0].client.platform_version
    parts = (_source_fingerprint(), _package_versions(), config, env, devices, platform)
    return hashlib.sha256(repr(parts).encode()).hexdigest()


def entry_path(name: str, key) -> str | None:
    """The file of program ``name`` with caller key ``key`` (a value with a stable ``repr``)."""
    if _DIR is None:
        return None
    digest = hashlib.sha256(repr((name, key, fingerprint())).encode()).hexdigest()[:32]
    return os.path.join(_DIR, f"{name}-{digest}{SUFFIX}")


def load_or_compile(name: str, key, fn, args, donate_first: bool = False):
    """``jax.jit(fn)`` compiled for ``args`` (arrays or ``jax.ShapeDtypeStruct``s, one device;
    ``donate_first``: the first argument's buffers are donated), its traced program loaded from
    the cache when the cache holds it. Returns ``(program, loaded)``: ``program(*args)`` returns
    what ``fn`` returns; ``loaded`` says the program was not traced here."""
    from jax import export

    jitted = jax.jit(fn, donate_argnums=(0,) if donate_first else ())
    path = entry_path(name, key)
    if path is None:
        return jitted.lower(*args).compile(), False
    leaves, in_tree = jax.tree.flatten(args)
    specs = [jax.ShapeDtypeStruct(tuple(getattr(x, "shape", ())), x.dtype) for x in leaves]
    exported, out_tree, loaded = None, None, False
    if os.path.exists(path):
        try:
            with open(path, "rb") as f:
                saved_in_tree, out_tree, blob = pickle.load(f)
            if saved_in_tree != in_tree:
                raise ValueError("its inputs are not these")
            exported = export.deserialize(bytearray(blob))
            if [(tuple(a.shape), a.dtype) for a in exported.in_avals] != [(s.shape, s.dtype) for s in specs]:
                raise ValueError("its input shapes are not these")
            os.utime(path)  # recently used
            loaded = True
        except Exception as err:  # noqa: BLE001 - any unreadable entry is traced again
            warnings.warn(f"program cache: could not load {path} ({type(err).__name__}: {err}); tracing it again",
                          stacklevel=2)
            _remove(path)
            exported = None
    if exported is None:
        exported, out_tree = _export(fn, in_tree, specs)
        if exported is None:  # not exportable: compiled as jax.jit would
            return jitted.lower(*args).compile(), False
        _store(path, lambda: (in_tree, out_tree, exported.serialize()))

    def call(*flat):
        return exported.call(*flat)

    # a module name of its own (XLA:CPU resolves a loaded executable's kernels by module name)
    call.__name__ = call.__qualname__ = f"jumpjax_{name}"
    donate = tuple(range(len(jax.tree.leaves(args[0])))) if donate_first else ()
    return _Program(jax.jit(call, donate_argnums=donate).lower(*specs).compile(), out_tree), loaded


class _Program:
    """A compiled exported program, called with the original pytrees."""

    def __init__(self, compiled, out_tree):
        self._compiled, self._out_tree = compiled, out_tree

    def __call__(self, *args):
        return jax.tree.unflatten(self._out_tree, self._compiled(*jax.tree.leaves(args)))


def shapes(name: str, key, trace):
    """The shapes and dtypes (a pytree of ``jax.ShapeDtypeStruct``) of a program's output, from
    the cache when it holds them; else ``trace()`` (such a pytree, or anything with ``shape`` and
    ``dtype`` leaves), stored. Returns ``(shapes, loaded)``; with the cache off, ``trace()``."""
    path = entry_path(name, key)
    if path is not None and os.path.exists(path):
        try:
            with open(path, "rb") as f:
                tree, leaves = pickle.load(f)
            os.utime(path)  # recently used
            return jax.tree.unflatten(tree, [jax.ShapeDtypeStruct(s, d) for s, d in leaves]), True
        except Exception as err:  # noqa: BLE001 - any unreadable entry is traced again
            warnings.warn(f"program cache: could not load {path} ({type(err).__name__}: {err}); tracing it again",
                          stacklevel=2)
            _remove(path)
    leaves, tree = jax.tree.flatten(trace())
    out = [jax.ShapeDtypeStruct(tuple(x.shape), x.dtype) for x in leaves]
    if path is not None:
        _store(path, lambda: (tree, [(x.shape, x.dtype.name) for x in out]))
    return jax.tree.unflatten(tree, out), False


def forget(name: str, key) -> None:
    """Drops the entry of ``name`` and ``key`` (one that proved wrong)."""
    path = entry_path(name, key)
    if path is not None:
        _remove(path)


def _export(fn, in_tree, specs):
    """(``fn`` over flat leaves, exported; the tree of its outputs), or (None, None)."""
    from jax import export

    out = {}

    def flat(*leaves):
        flat_out, out["tree"] = jax.tree.flatten(fn(*jax.tree.unflatten(in_tree, leaves)))
        return flat_out

    checks = [export.DisabledSafetyCheck.custom_call(name) for name in _CUSTOM_CALLS]
    try:
        return export.export(jax.jit(flat), disabled_checks=checks)(*specs), out["tree"]
    except Exception as err:  # noqa: BLE001 - not exportable: compiled without the cache
        warnings.warn(f"program cache: cannot export this program ({type(err).__name__}: {err}); compiling it",
                      stacklevel=3)
        return None, None


def _store(path: str, entry) -> None:
    """Writes ``entry()`` pickled, atomically (a reader sees the whole entry or none), and drops the
    least recently used entries beyond ``KEEP``; an entry that cannot be serialized is not kept."""
    try:
        blob = pickle.dumps(entry(), protocol=pickle.HIGHEST_PROTOCOL)
    except Exception as err:  # noqa: BLE001
        warnings.warn(f"program cache: {os.path.basename(path)} cannot be stored ({type(err).__name__}: {err})",
                      stacklevel=3)
        return
    fd, tmp = tempfile.mkstemp(dir=os.path.dirname(path), suffix=".tmp")
    with os.fdopen(fd, "wb") as f:
        f.write(blob)
    os.replace(tmp, path)
    entries = sorted(pathlib.Path(path).parent.glob("*" + SUFFIX), key=lambda p: p.stat().st_mtime)
    for old in entries[:-KEEP]:
        _remove(str(old))


def _remove(path: str) -> None:
    try:
        os.remove(path)
    except OSError:
        pass
