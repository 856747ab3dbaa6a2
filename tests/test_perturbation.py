"""Named perturbations of the simulated robot: identity, what each one changes, both engines, DR."""

import dataclasses

import jax
import numpy as np
import pytest

from jumpjax.jump import mujoco_c, perturbation as P
from jumpjax.jump.config import SimConfig, SimParams
from jumpjax.jump.model import load
from jumpjax.jump.simulator import Simulator

pytestmark = pytest.mark.cpu_seconds(55)  # scheduling only (conftest.py)

CFG = SimConfig(ik="closed_form")  # the closed-form IK: fast, and the perturbations act on the physics alone
TARGET = np.array([0.5, 0.0, 0.3])
ACTION = np.zeros(5)
# every name at its nominal value, written out in physical units
IDENTITY = {"mass": 1.0, **{f"mass.{link}": 1.0 for link in P.LINKS}, "com.x": 0.0, "com.y": 0.0, "com.z": 0.0,
            "friction": CFG.foot_friction, "solref.timeconst": CFG.contact_solref[0],
            "solref.dampratio": CFG.contact_solref[1], "kp": 1.0, "kd": 1.0, "tau_max": 8.0, "delay": 0,
            "damping": 0.0, "armature": 0.0}
# the model fields each name may change (none: it acts on the actuators)
CHANGES = {"mass": {"body_mass", "body_inertia"}, "com": {"body_ipos"}, "friction": {"pair_friction"},
           "solref": {"pair_solref"}, "damping": {"dof_damping"}, "armature": {"dof_armature"},
           "kp": set(), "kd": set(), "tau_max": set(), "delay": set()}
OFF_NOMINAL = {"mass": 1.3, "mass.base": 1.3, "mass.hip": 1.3, "mass.upper_leg": 1.3, "mass.lower_leg": 1.3,
               "mass.foot": 1.3, "com.x": 0.01, "com.y": -0.01, "com.z": 0.02, "friction": 0.4,
               "solref.timeconst": 0.01, "solref.dampratio": 0.5, "kp": 0.7, "kd": 1.5, "tau_max": 6.0, "delay": 3,
               "damping": 0.02, "armature": 0.001}


def _c_jump(values, target=TARGET, action=ACTION):
    return mujoco_c.jump(load(CFG), mujoco_c.numpy_params(SimParams()), target, action,
                         None if values is None else P.make(values, CFG))


def test_every_name_has_an_off_nominal_case_and_an_identity():
    assert set(OFF_NOMINAL) == set(P.NAMES) == set(IDENTITY)


def test_absolute_torque_limits_are_relative_to_the_reference_limit():
    # tau_max=V is stored as V / NOMINAL_TAU_MAX: that must be SimParams' default limit
    assert P.NOMINAL_TAU_MAX == float(SimParams().tau_max)
    np.testing.assert_allclose(P.make({"tau_max": 6.0}, CFG).tau_max, 6.0 / float(SimParams().tau_max))


def test_identity_perturbation_reproduces_the_nominal_jump_exactly():
    pert = P.make(IDENTITY, CFG)
    nominal = {k: np.array(v) for k, v in P.Perturbation.nominal(np.float64, np).__dict__.items()}
    assert all(np.array_equal(getattr(pert, k), v) for k, v in nominal.items())
    # MuJoCo C: the unperturbed path uses the model as loaded, the identity one a perturbed copy
    plain, same = _c_jump(None), _c_jump(IDENTITY)
    for a, b in zip(jax.tree.leaves(plain), jax.tree.leaves(same)):
        np.testing.assert_array_equal(a, b)
    # MJX: the identity model has the nominal model's fields bit for bit
    sim = Simulator(CFG)
    model = sim.perturbed_model(pert.cast(sim.dtype))
    for field in P.MODEL_FIELDS:
        np.testing.assert_array_equal(np.asarray(getattr(model, field)), np.asarray(getattr(sim.model, field)))


@pytest.mark.parametrize("name", sorted(P.NAMES))
def test_each_perturbation_changes_only_the_fields_it_names(name):
    model = load(CFG).model
    nominal = {f: getattr(model, f).copy() for f in P.MODEL_FIELDS}
    pert = P.make({name: OFF_NOMINAL[name]}, CFG)
    fields = P.model_fields(np, nominal, P.body_links(model), pert)
    changed = {f for f in P.MODEL_FIELDS if not np.array_equal(fields[f], nominal[f])}
    assert changed == CHANGES[name.split(".")[0]]
    params = SimParams().cast(np.float64, np)
    act = P.actuator(params, pert)
    moved = {k for k in ("kp", "kd", "tau_max") if getattr(act, k) != getattr(params, k)}
    assert moved == ({name} if name in ("kp", "kd", "tau_max") else set())
    if name == "mass.lower_leg":  # one link only: 1.3 x its mass, the others untouched
        body = model.body("lf_lower_leg").id
        np.testing.assert_allclose(fields["body_mass"][body], 1.3 * model.body_mass[body])
        assert np.sum(fields["body_mass"] != model.body_mass) == 1
    if name == "friction":  # both foot pairs, sliding friction only; absolute mu
        np.testing.assert_allclose(fields["pair_friction"][:, :2], 0.4)
        np.testing.assert_array_equal(fields["pair_friction"][:, 2:], model.pair_friction[:, 2:])


def test_mass_then_a_link_multiply():
    pert = P.make({"mass": 1.1, "mass.base": 1.2}, CFG)
    np.testing.assert_allclose(pert.link_mass, [1.1 * 1.2, 1.1, 1.1, 1.1, 1.1])


def test_delay_queue_applies_the_torque_set_d_steps_ago():
    hold = np.array([0.1, -0.2, 0.3])
    for delay in range(P.MAX_DELAY + 1):
        queue = np.tile(hold, (P.MAX_DELAY, 1))
        applied = []
        for k in range(8):
            tau = np.full(3, float(k + 1))
            out, queue = P.delayed_torque(np, queue, tau, delay)
            applied.append(out)
        expected = [hold if k < delay else np.full(3, float(k - delay + 1)) for k in range(8)]
        np.testing.assert_array_equal(np.array(applied), np.array(expected))


def test_mjx_honours_every_perturbation_per_jump_in_one_batch_and_agrees_with_mujoco_c():
    conds = [{}, {"mass": 1.2}, {"mass.lower_leg": 2.0}, {"friction": 0.1}, {"solref.timeconst": 0.02}, {"kp": 0.5},
             {"kd": 3.0}, {"tau_max": 3.0}, {"delay": 5}, {"damping": 0.05}, {"armature": 0.005}, {"com.x": 0.02}]
    batch = P.stack([P.make(c, CFG) for c in conds])
    n = len(conds)
    targets, actions = np.tile(TARGET, (n, 1)), np.tile(ACTION, (n, 1))
    mjx = jax.jit(Simulator(CFG).rollout)(SimParams.default(), targets, actions, batch).records
    c = mujoco_c.rollout(SimParams(), targets, actions, CFG, perturbation=batch)
    gap = np.linalg.norm(np.asarray(mjx.c_end) - c.c_end, axis=-1)
    assert np.all(gap < 5e-3), dict(zip(map(str, conds), gap))
    moved = np.linalg.norm(c.c_end - c.c_end[0], axis=-1)
    for cond, m in zip(conds[1:-1], moved[1:-1]):
        assert m > 0.01, f"{cond} did not change the landing ({m:.4f} m)"
    # the base only translates, so its CoM position does not enter the dynamics: the landing (the
    # controller's nominal CoM estimate) is unchanged, although the model's body_ipos moved
    np.testing.assert_allclose(c.c_end[-1], c.c_end[0], atol=1e-9)
    # a heavier robot, or a heavier shank, lands shorter along the jump for the same action
    direction = (TARGET - np.asarray(CFG.c0))[:2] / np.linalg.norm((TARGET - np.asarray(CFG.c0))[:2])
    reach = (c.c_end[:, :2] - np.asarray(CFG.c0)[:2]) @ direction
    assert reach[1] < reach[0] - 0.05 and reach[2] < reach[0] - 0.01


def _stance_slip(mu):
    """Largest horizontal displacement of the foot while it is still on the ground before the
    first lift-off (MuJoCo C, every step)."""
    monopod = load(CFG)
    foot = monopod.model.geom("foot").id
    radius = monopod.foot_radius
    stepper = mujoco_c.steps(monopod, mujoco_c.numpy_params(SimParams()), TARGET, ACTION, every=1,
                             perturbation=P.make({"friction": mu}, CFG))
    start, slip = None, 0.0
    for data in stepper:
        on_ground = data.geom_xpos[foot][2] < radius + 1e-3
        if not on_ground and start is not None:
            break
        if on_ground:
            start = data.geom_xpos[foot][:2].copy() if start is None else start
            slip = max(slip, float(np.linalg.norm(data.geom_xpos[foot][:2] - start)))
    return slip


def test_lower_friction_slides_further():
    slips = [_stance_slip(mu) for mu in (1.0, 0.3, 0.1)]
    assert slips[1] > slips[0] + 0.005 and slips[2] > slips[1] + 0.01, slips


@pytest.mark.parametrize("text, message", [
    ("mass=1.1,stiffness=2", "unknown perturbation 'stiffness'"),
    ("mass=3", "out of range"),
    ("friction=nan", "out of range"),
    ("delay=2.5", "whole number"),
    ("delay=6", "out of range"),
    ("tau_max=9", "out of range"),
    ("mass", "not NAME=VALUE"),
    ("kp=fast", "not a number"),
])
def test_bad_perturbations_get_a_clear_error(text, message):
    with pytest.raises(ValueError, match=message):
        P.parse(text)


@pytest.mark.parametrize("text, message", [
    ("mass=1.2:0.8", "low 1.2 > high 0.8"),
    ("mass=0.1:1.2", "out of range"),
    ("gravity=1:2", "unknown perturbation"),
    ("mass=a:b", "bounds must be numbers"),
])
def test_bad_randomisation_ranges_get_a_clear_error(text, message):
    with pytest.raises(ValueError, match=message):
        SimConfig(randomize=text)


def test_randomisation_draws_within_its_ranges_and_leaves_the_rest_nominal():
    cfg = SimConfig(randomize="mass=0.8:1.2,friction=0.5:1.0,delay=0:5,kp=0.9")
    keys = jax.random.split(jax.random.key(0), 2000)
    draws = jax.vmap(lambda k: P.sample(k, cfg.randomization, cfg, np.float64))(keys)
    mass = np.asarray(draws.link_mass)
    assert np.all(mass == mass[:, :1]) and 0.8 <= mass.min() < 0.82 and 1.18 < mass.max() <= 1.2
    friction = np.asarray(draws.friction) * cfg.foot_friction
    assert 0.5 <= friction.min() < 0.52 and 0.98 < friction.max() <= 1.0
    assert set(np.asarray(draws.delay).tolist()) == {0, 1, 2, 3, 4, 5}
    np.testing.assert_allclose(np.asarray(draws.kp), 0.9)
    for field in ("kd", "tau_max", "solref", "base_com", "damping", "armature"):
        drawn, nominal = np.asarray(getattr(draws, field)), getattr(P.Perturbation.nominal(np.float64, np), field)
        np.testing.assert_array_equal(drawn, np.broadcast_to(nominal, drawn.shape))
    again = jax.vmap(lambda k: P.sample(k, cfg.randomization, cfg, np.float64))(keys)
    np.testing.assert_array_equal(np.asarray(again.link_mass), mass)


def test_randomised_robots_depend_on_the_episode_index_only():
    from jumpjax.grl import trainer
    from jumpjax.runs.run_config import make_config

    cfg = make_config("tiny", ["sim.randomize=mass=0.8:1.2,delay=0:5"])
    state = type("S", (), {"target_key": jax.random.PRNGKey(3)})()
    sim = type("Sim", (), {"dtype": np.float64})()
    a = trainer.randomized_robots(np.array([5, 6, 7]), state, cfg, sim)
    b = trainer.randomized_robots(np.array([7, 5]), state, cfg, sim)
    np.testing.assert_array_equal(np.asarray(a.link_mass)[[2, 0]], np.asarray(b.link_mass))
    assert len(set(np.asarray(a.link_mass)[:, 0].tolist())) == 3
    assert trainer.randomized_robots(np.array([5]), state, dataclasses.replace(
        cfg, sim=dataclasses.replace(cfg.sim, randomize="")), sim) is None
