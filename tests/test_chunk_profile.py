"""bench/chunk_profile.py: the profile's bookkeeping (op names, scopes, self times, busy time),
each against a hand-made case, and one real profile of a small program with named scopes."""

import glob
import re
import types

import jax
import jax.numpy as jnp
import pytest

from conftest import load_bench

profile = load_bench("chunk_profile")

HLO = """
%fused_computation (param_0: f32[4]) -> f32[4] {
  ROOT %sine.1 = f32[4]{0} sine(%param_0), metadata={op_name="jit(f)/while/body/refill/sin" stack_frame_id=3}
}
ENTRY %main (p: f32[4]) -> f32[4] {
  %p = f32[4]{0} parameter(0)
  %copy.3 = f32[4]{0} copy(%p)
  %loop_sine_fusion = f32[4]{0} fusion(%p), kind=kLoop, calls=%fused_computation, metadata={op_name="jit(f)/while/body/refill/sin"}
  ROOT %while.7 = f32[4]{0} while(%loop_sine_fusion), condition=%c, body=%b, metadata={op_name="jit(f)/while"}
}
"""


def test_op_names_reads_each_instruction_s_jax_name():
    names = profile.op_names(HLO)
    assert names == {"sine.1": "jit(f)/while/body/refill/sin", "loop_sine_fusion": "jit(f)/while/body/refill/sin",
                     "while.7": "jit(f)/while",
                     "copy.3": "jit(f)/while/body/refill/sin"}  # XLA's, unnamed: its computation's first name
    assert "param_0" not in names and "p" not in names  # parameters carry no name


@pytest.mark.parametrize("op_name, part", [
    ("jit(c)/while/body/harvest/vmap(updates)/while/body/dot_general", "updates"),  # inside harvest, under vmap
    ("jit(c)/while/body/harvest/updates/transpose(jvp(mlp))/dot", "updates"),
    ("jit(c)/while/body/harvest/scatter", "harvest"),
    ("jit(c)/while/body/physics/while/body/closed_call/vmap(step)/forward", "physics"),
    ("jit(c)/while/body/vmap(refill)/threefry2x32", "refill"),
    ("jit(c)/while/body/select_n", "loop"),
    ("jit(c)/while/body/refill_more/add", "loop"),  # a name that only begins like a scope
    ("", "loop"),
])
def test_part_of_finds_the_innermost_named_scope(op_name, part):
    assert profile.part_of(op_name) == part


def _event(start, duration):
    return types.SimpleNamespace(start_ns=start, duration_ns=duration)


def test_self_times_subtract_the_nested_events():
    # 0..10 holds 1..4 (which holds 2..3) and 5..7; 12..13 stands alone
    events = [_event(5, 2), _event(0, 10), _event(12, 1), _event(2, 1), _event(1, 3)]
    got = {(e.start_ns, e.duration_ns): t for e, t in profile.self_times(events)}
    assert got == {(0, 10): 10 - 3 - 2, (1, 3): 3 - 1, (2, 1): 1, (5, 2): 2, (12, 1): 1}
    assert sum(got.values()) == 10 + 1  # the self times tile the busy time of one timeline


def test_busy_time_is_the_union_of_the_intervals():
    assert profile.busy_ns([(0, 4), (2, 6), (8, 9), (8.5, 8.7)]) == 6 + 1
    assert profile.busy_ns([]) == 0


def test_a_real_profile_puts_each_scope_s_ops_in_its_part(tmp_path):
    def f(x):
        with jax.named_scope("physics"):
            y = jax.lax.fori_loop(0, 40, lambda i, c: jnp.tanh(c @ x), x)
        with jax.named_scope("refill"):
            y = y + 1.0
        return y

    compiled = jax.jit(f).lower(jnp.ones((192, 192), jnp.float32)).compile()
    x = jnp.ones((192, 192), jnp.float32)
    compiled(x).block_until_ready()
    with jax.profiler.trace(str(tmp_path)):
        compiled(x).block_until_ready()
    text = compiled.as_text()
    module = re.match(r"HloModule ([\w.\-]+)", text)[1]
    xplane = glob.glob(str(tmp_path / "**" / "*.xplane.pb"), recursive=True)[0]
    got = profile.device_time(xplane, module, profile.op_names(text))
    parts = got["parts_ms"]
    assert set(parts) <= {"physics", "refill", "loop"} and "physics" in parts
    assert parts["physics"] > parts.get("refill", 0.0)  # 40 matrix products against one addition
    assert sum(parts.values()) == pytest.approx(got["op_ms"])
    assert 0 < got["busy_ms"] and got["launches"] >= 40 and got["module_matched"]
    renamed = profile.device_time(xplane, "another_module", profile.op_names(text))  # falls back on the op names
    assert not renamed["module_matched"] and renamed["parts_ms"].keys() == parts.keys()


def test_a_start_off_the_chunk_boundaries_is_refused_before_any_compile(tmp_path):
    with pytest.raises(ValueError, match="not a chunk boundary"):  # tiny's chunks end at 48, 96, ...
        profile.profile_agents("tiny", 1, 50, 48, [], False, str(tmp_path))
    assert not list(tmp_path.iterdir())  # no run directory was made
