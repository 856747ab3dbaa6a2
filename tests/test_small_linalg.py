"""The element-wise Cholesky that MJX's step traces (``SimConfig.linalg="unrolled"``): the same
factor and solution as the library's, checked against numpy, and the swap confined to its block."""

import threading

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jumpjax import SimConfig, Simulator
from jumpjax.jump import simulator, small_linalg
from jumpjax.runs import run_config


def _spd(rng, n, batch=()):
    a = rng.normal(size=batch + (n, n))
    return a @ np.swapaxes(a, -1, -2) + n * np.eye(n)


@pytest.mark.parametrize("n", [1, 2, 3, 6, 8])
@pytest.mark.parametrize("lower", [False, True])
def test_factor_and_solve_match_numpy_batched(n, lower):
    rng = np.random.default_rng(n)
    a, b = _spd(rng, n, (4, 3)), rng.normal(size=(4, 3, n))
    factor = jax.vmap(jax.vmap(lambda m: small_linalg.cho_factor(m, lower=lower)[0]))(a)
    low = np.linalg.cholesky(a)  # lower, zeros above
    np.testing.assert_allclose(factor, low if lower else np.swapaxes(low, -1, -2), rtol=1e-12, atol=1e-12)
    x = jax.vmap(jax.vmap(lambda c, v: small_linalg.cho_solve((c, lower), v)))(factor, b)
    np.testing.assert_allclose(x, np.linalg.solve(a, b[..., None])[..., 0], rtol=1e-10, atol=1e-12)
    # several right-hand sides at once, unbatched
    rhs = rng.normal(size=(n, 2))
    np.testing.assert_allclose(small_linalg.cho_solve((factor[0, 0], lower), rhs), np.linalg.solve(a[0, 0], rhs),
                               rtol=1e-10, atol=1e-12)


def test_not_positive_definite_gives_nan_and_large_systems_keep_the_library():
    bad = jnp.array([[1.0, 2.0], [2.0, 1.0]])  # eigenvalues 3 and -1
    assert np.isnan(np.asarray(small_linalg.cho_factor(bad)[0])).any()
    big = _spd(np.random.default_rng(0), 9)  # MAX_N is 8
    ours, lib = small_linalg.cho_factor(big), small_linalg._library_cho_factor(big)
    np.testing.assert_array_equal(ours[0], lib[0])
    assert "cholesky" in str(jax.make_jaxpr(lambda m: small_linalg.cho_factor(m)[0])(big))
    # up to 8 x 8 (MJX's 6 x 6 with room) the factorisation is element-wise
    eight = _spd(np.random.default_rng(1), 8)
    assert "cholesky" not in str(jax.make_jaxpr(lambda m: small_linalg.cho_factor(m)[0])(eight))


def test_the_swap_holds_inside_its_block_only():
    library = (jax.scipy.linalg.cho_factor, jax.scipy.linalg.cho_solve)
    with small_linalg.mjx_linalg():
        assert jax.scipy.linalg.cho_factor is small_linalg.cho_factor
        with small_linalg.mjx_linalg():  # nested: still swapped after the inner block
            pass
        assert jax.scipy.linalg.cho_solve is small_linalg.cho_solve
    assert (jax.scipy.linalg.cho_factor, jax.scipy.linalg.cho_solve) == library
    with pytest.raises(RuntimeError):
        with small_linalg.mjx_linalg():
            raise RuntimeError("a failed trace")
    assert (jax.scipy.linalg.cho_factor, jax.scipy.linalg.cho_solve) == library
    # another thread waits for the block: it never sees (nor restores) a half-made swap
    seen, inside = [], threading.Event()

    def other():
        inside.wait()
        with small_linalg.mjx_linalg():
            seen.append(jax.scipy.linalg.cho_factor is small_linalg.cho_factor)
        seen.append(jax.scipy.linalg.cho_factor)

    thread = threading.Thread(target=other)
    thread.start()
    with small_linalg.mjx_linalg():
        inside.set()
        thread.join(0.2)
        assert thread.is_alive()  # held at the lock
    thread.join()
    assert seen == [True, library[0]]
    assert jax.scipy.linalg.cho_factor is library[0]


def test_mjx_step_unrolled_calls_no_library_factorisation():
    """The unrolled step's program has no Cholesky or triangular-solve call left (its physics is
    checked against MuJoCo C in test_simulator.py::test_mjx_matches_mujoco_c); the library's has."""
    sim = Simulator(SimConfig())
    jaxprs = {name: str(jax.make_jaxpr(simulator._MJX_STEP[name])(sim.model, sim.data0)) for name in ("unrolled", "library")}
    for primitive in ("cholesky", "triangular_solve"):
        assert primitive in jaxprs["library"] and primitive not in jaxprs["unrolled"], primitive
    # and a Simulator follows its config
    library = Simulator(SimConfig(linalg="library"))
    step = lambda s: jax.make_jaxpr(s.advance)(s.physics0, jnp.zeros(3, s.dtype), s.physics0.mocap_pos)
    assert "cholesky" in str(step(library)) and "cholesky" not in str(step(sim))


def test_linalg_is_a_checked_choice_and_older_run_directories_keep_the_library():
    assert SimConfig().linalg == "unrolled"
    with pytest.raises(ValueError, match="sim.linalg must be one of"):
        SimConfig(linalg="lapack")
    data = run_config.to_dict(run_config.make_config("tiny"))
    assert run_config.from_dict(data).sim.linalg == "unrolled"
    del data["sim"]["linalg"]
    assert run_config.from_dict(data).sim.linalg == "library"
    assert run_config.make_config("tiny", ["sim.linalg=library"]).sim.linalg == "library"
    from jumpjax.e2e import config as e2e_config  # the E2E baseline's run directories too

    data = e2e_config.to_dict(e2e_config.make_config())
    assert e2e_config.from_dict(data).sim.linalg == "unrolled"
    del data["sim"]["linalg"]
    assert e2e_config.from_dict(data).sim.linalg == "library"


def test_the_throughput_bench_has_the_library_as_the_ab_of_each_mode():
    from conftest import load_bench
    from jumpjax.jump.config import FAST_SOLVER

    modes = load_bench("throughput").MODES
    for name in ("fast", "fast-closed", "accurate"):
        assert SimConfig(**modes[f"{name}-library"]) == SimConfig(**dict(modes[name], linalg="library")), name
        assert SimConfig(**modes[name]).linalg == "unrolled"
    assert SimConfig(**modes["fast"]) == SimConfig(**FAST_SOLVER)


def test_the_paired_pool_bench_differences_its_two_rounds_and_refuses_one_mode(monkeypatch, capsys):
    """bench/pool_ab.py: useful steps per second between the 3 B and 8 B rounds (the common ramp-up
    removed), from each program's own count; fewer than two modes, or an unknown one, is refused."""
    from conftest import load_bench

    ab = load_bench("pool_ab")
    clock = iter([10.0, 11.0, 20.0, 23.0])  # round 3 takes 1 s, round 8 takes 3 s
    monkeypatch.setattr(ab.throughput.time, "perf_counter", lambda: next(clock))
    programs = [(lambda *a, n=n: (None, None, jnp.int32(n), jnp.int32(n), jnp.int32(n // 5)), (), 0.0) for n in (100, 500)]
    assert ab.steady_useful_steps_per_s(programs) == pytest.approx((500 - 100) / (3.0 - 1.0))
    # throughput.py's rows difference the same two rounds: every rate, and useful over computed
    rates = ab.throughput.steady_rates(dict(seconds=1.0, jumps=20, useful=90, computed=100),
                                       dict(seconds=3.0, jumps=100, useful=450, computed=500))
    assert rates == pytest.approx(dict(seconds=2.0, jumps_per_s=40.0, useful_steps_per_s=180.0,
                                       computed_steps_per_s=200.0, useful_fraction=0.9))
    for modes in ("fast", "fast,warp"):
        monkeypatch.setattr("sys.argv", ["pool_ab.py", "--modes", modes])
        with pytest.raises(SystemExit) as exit_:
            ab.main()
        assert exit_.value.code == 2
        assert "give two or more modes" in capsys.readouterr().err
