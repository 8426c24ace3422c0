"""The compiled plant loop (atls/sim/_cplant.c) and the lean control cycle (atls/sim/cycle.py, atls/sim/_ccycle.c)
against the reference, the Python loop with the callback: the same bits in every logged value, count
and metric, on every run of every experiment in experiments/ (issue 14); and the loop's own
guarantees (MuJoCo errors, installed callbacks, version binding, the fall-back and its warning)."""

from __future__ import annotations

import dataclasses
import math
import os
import subprocess
import sys
import tomllib
from pathlib import Path

import mujoco
import numpy as np
import pytest

from atls.core.bounds import KBE, JointVelocity, ReferenceEvaluator
from atls.sim import cycle, plant
from atls import scalers
from atls.experiment.compare import TimedScaler
from atls.experiment.config import load_experiment
from atls.experiment.spec import RunSpec
from atls.sim.noise import NoiseSpec
from atls.experiment.prepare import prepare
from atls.experiment.run import choose, run
from atls.scalers import PathSample
from atls.scalers.atls import ATLSScaler
from atls.experiment.summary import summary_row

REPO_ROOT = Path(__file__).resolve().parents[1]
COMPILED = plant.IMPLEMENTATION == "C" and cycle.IMPLEMENTATION == "C"
needs_c = pytest.mark.skipif(not COMPILED, reason="atls.sim._cplant / atls.sim._ccycle not built")

MAX_DURATION = 4.0
"""Runs are cut to this many seconds (the paper's first time-law break, the saturations, the 'too fast'
cases' loss of the path all lie within it): the suite stays short."""

COMBOS = [("C", "Python"), ("C", "C")]
"""Compared with the reference ("Python", "Python"): the compiled loop with each cycle."""


def _experiment_files() -> list[Path]:
    """Every experiment of experiments/ (suite files, with a [suite] section, are not experiments)."""
    files = sorted((REPO_ROOT / "experiments").glob("*.toml"))
    return [f for f in files if "suite" not in tomllib.loads(f.read_text())]


CASES = [(f, r.name) for f in _experiment_files() for r in load_experiment(f).runs]


def _same(a, b) -> bool:
    if isinstance(a, float) and isinstance(b, float):
        return np.float64(a).tobytes() == np.float64(b).tobytes()
    return type(a) is type(b) and a == b


def assert_identical(ref, out) -> None:
    """Every logged value, the clip counts and every metric, bit for bit."""
    la, lb = ref.log, out.log
    assert la.length == lb.length == la.n_samples
    if la.table.tobytes() != lb.table.tobytes():
        bad = np.argwhere(la.table.view(np.int64) != lb.table.view(np.int64))
        raise AssertionError(f"{len(bad)} logged values differ, first at row, column {bad[0].tolist()}")
    assert la.clipped_steps.tobytes() == lb.clipped_steps.tobytes(), "velocity-clipped step counts differ"
    ma, mb = ref.metrics.as_dict(), out.metrics.as_dict()
    for key in ma:
        assert _same(ma[key], mb[key]), (key, ma[key], mb[key])


def _reference_and_compiled(prepared, spec, **run_args) -> list:
    ref = run(prepared, spec, plant_loop="Python", control_cycle="Python", **run_args)
    assert (ref.plant_loop, ref.control_cycle) == ("Python", "Python")
    outs = []
    for loop, cyc in COMBOS:
        out = run(prepared, spec, plant_loop=loop, control_cycle=cyc, **run_args)
        assert (out.plant_loop, out.control_cycle) == (loop, cyc)
        assert_identical(ref, out)
        outs.append(out)
    return [ref, *outs]


@pytest.fixture(scope="module")
def prepared_cache():
    return {}


@needs_c
@pytest.mark.parametrize("file, name", CASES, ids=[f"{f.stem}-{r}" for f, r in CASES])
def test_every_run_of_every_experiment_is_bit_identical(file, name, prepared_cache):
    if file not in prepared_cache:
        e = load_experiment(file)
        prepared_cache[file] = prepare(e.replace(duration=min(e.duration, MAX_DURATION)))
    p = prepared_cache[file]
    _reference_and_compiled(p, p.experiment.run(name))


@pytest.fixture(scope="module")
def sweep_template():
    e = load_experiment(REPO_ROOT / "experiments" / "paper_cartesian_sweep.toml")
    return prepare(e.replace(duration=1.5), build_scalers=False)


@needs_c
@pytest.mark.parametrize("scaler", ["none", "atls", "atls_lookahead", "dahl_nielsen", "symmetric", "ruckig", "toppra"])
def test_every_builtin_scaler_with_dropouts_and_model_mismatch(scaler, sweep_template):
    """Each scaler of the sweep (its KBE evaluated by the kernel), noise at twice the paper's with 2 %
    dropouts, the model's masses 20 % high."""
    spec = RunSpec("noise", scaler, scalers.effective(scaler), NoiseSpec("uniform", 4e-2, 0.16, seed=5, nan_rate=0.02),
                   mass_scale=1.2)
    ref, *_ = _reference_and_compiled(sweep_template, spec)
    assert ref.metrics.dropouts > 0


@needs_c
@pytest.mark.parametrize("integrator", ["EULER", "IMPLICITFAST", "RK4"])
@pytest.mark.parametrize("saturate", [True, False])
def test_other_integrators_and_no_saturation(integrator, saturate):
    """The controller is sampled before a period's first step, where the callback sees the same state,
    under every integrator; with the velocity and torque saturations on and off."""
    e = load_experiment("paper_cartesian")
    e = e.replace(duration=1.0, integrator=integrator, velocity_saturation=saturate, torque_saturation=saturate)
    tl = e.timelaw
    e = e.replace(timelaw=dataclasses.replace(tl, params={**tl.params, "time_scale": 0.1}))  # 10x: both saturate
    ref, *_ = _reference_and_compiled(prepare(e), e.run("no_filter_noise"))
    assert (ref.metrics.velocity_saturation_s > 0) == saturate
    assert ref.metrics.torque_saturation_s > 0


@needs_c
def test_geared_motors_in_reverse_order(tmp_path):
    """ctrl[a] = tau[j] / gear through a non-identity actuator map."""
    text = (REPO_ROOT / "models" / "cartesian_planar.xml").read_text()
    old = ('<motor name="tau1" joint="q1" ctrlrange="-15 15" forcerange="-15 15"/>\n'
           '    <motor name="tau2" joint="q2" ctrlrange="-15 15" forcerange="-15 15"/>')
    assert old in text
    p = tmp_path / "geared.xml"
    p.write_text(text.replace(old, '<motor name="tau2" joint="q2" gear="2" ctrlrange="-7.5 7.5"/>\n'
                                   '    <motor name="tau1" joint="q1" gear="2" ctrlrange="-7.5 7.5"/>'))
    e = load_experiment("paper_cartesian")
    e = e.replace(model=str(p), limits={"tau_max": (15.0, 15.0)}, duration=1.0)
    _reference_and_compiled(prepare(e), e.run("filter_noise"))


class _NaNScaler:
    """``none`` whose acceleration is NaN every 50th sample (the torque is then held, (6))."""

    name = "test_nan"

    def __init__(self, context, options):
        from atls.scalers.none import NoScaler

        self.inner = NoScaler(context, options)

    def reset(self):
        self.inner.reset()

    def sample(self, k, t, q, qdot):
        ps = self.inner.sample(k, t, q, qdot)
        return ps._replace(xddot=math.nan) if k % 50 == 7 else ps


@needs_c
def test_foreign_terms_and_held_torque():
    """A wrapped scaler (it declares no KBE: its terms are copied into the kernel) and a non-finite
    command (the previous torque is held) give the reference's bits too."""
    e = load_experiment("paper_cartesian").replace(duration=0.6)
    p = prepare(e)
    _reference_and_compiled(p, e.run("filter_noise"), wrap=TimedScaler)
    scalers.register("test_nan")(_NaNScaler)
    try:
        ref, *_ = _reference_and_compiled(p, RunSpec("nan", "test_nan"))
    finally:
        scalers.REGISTRY.discard("test_nan")
    assert ref.metrics.torque_held_samples == 12


class _RaisingATLS(ATLSScaler):
    name = "test_raising_atls"

    def sample(self, k, t, q, qdot):
        if k == 5:
            raise KeyError("boom at 5")
        return super().sample(k, t, q, qdot)


@needs_c
def test_an_error_in_the_cycle_hands_the_kbe_back():
    scalers.register("test_raising_atls", options=ATLSScaler.atls_options)(_RaisingATLS)
    try:
        p = prepare(load_experiment("paper_cartesian").replace(duration=0.1), build_scalers=False)
        spec = RunSpec("boom", "test_raising_atls")
        with pytest.raises(KeyError, match="boom at 5"):
            run(p, spec)
        kbe = p.scaler(spec).scaler.kbe  # the scaler's own again, with the reference evaluator
        assert type(kbe.evaluator) is ReferenceEvaluator and kbe.evaluate == kbe.evaluator.evaluate
    finally:
        scalers.REGISTRY.discard("test_raising_atls")
    assert mujoco.get_mjcb_control() is None


class _SpyATLS(ATLSScaler):
    """``atls``, noting the evaluator of the KBE it reads at each sample (the Scaler protocol's ``kbe``)."""

    name = "test_spy_atls"
    seen: list[str] = []

    def sample(self, k, t, q, qdot):
        _SpyATLS.seen.append(type(self.kbe.evaluator).__name__)
        return super().sample(k, t, q, qdot)


class _ListedATLS(_SpyATLS):
    """``atls`` with a third constraint in its KBE's list (a tighter joint-velocity range): not the kernel's."""

    name = "test_listed_atls"

    def __init__(self, context, options):
        super().__init__(context, options)
        k, lim = self.kbe, context.limits
        extra = JointVelocity((0.6 * lim.qdot_min).tolist(), (0.6 * lim.qdot_max).tolist())
        self.kbe = KBE(k.dynamics, k.path, lim, k.kp, k.kv, k.torque_margin, constraints=k.constraints + (extra,))


@needs_c
@pytest.mark.parametrize("cls, in_kernel", [(_SpyATLS, "_KernelEvaluator"), (_ListedATLS, "ReferenceEvaluator")])
def test_the_lean_cycle_evaluates_the_kbe_it_can(cls, in_kernel):
    """The lean cycle gives the scaler, for the run, its KBE built with the kernel's evaluator where the
    KBE's constraints are the kernel's; a KBE with others keeps its own evaluator; same bits either way."""
    scalers.register(cls.name, options=ATLSScaler.atls_options)(cls)
    try:
        p = prepare(load_experiment("paper_cartesian").replace(duration=0.3), build_scalers=False)
        spec = RunSpec("spy", cls.name)
        _SpyATLS.seen.clear()
        _reference_and_compiled(p, spec)
        n = len(_SpyATLS.seen) // 3  # the reference, then each of COMBOS
        assert set(_SpyATLS.seen[: 2 * n]) == {"ReferenceEvaluator"} and set(_SpyATLS.seen[2 * n:]) == {in_kernel}
        assert type(p.scaler(spec).scaler.kbe.evaluator) is ReferenceEvaluator
    finally:
        scalers.REGISTRY.discard(cls.name)


def _chain(n: int) -> str:
    body = '<body pos="0 0 0.1"><joint type="hinge" axis="0 1 0"/><geom type="capsule" size=".02" fromto="0 0 0 0 0 .1"/>'
    return body * n + "</body>" * n


@needs_c
def test_a_mujoco_error_in_the_compiled_loop_raises(tmp_path, monkeypatch):
    """mju_error inside mj_step (a stack overflow in the collision stage) raises RuntimeError with MuJoCo's
    message, as mujoco.mj_step raises, instead of MuJoCo's default handler exiting the process."""
    monkeypatch.chdir(tmp_path)  # MuJoCo may write MUJOCO_LOG.TXT
    xml = f'<mujoco><size memory="48K"/><worldbody>{_chain(200)}</worldbody></mujoco>'
    m = mujoco.MjModel.from_xml_string(xml)
    with pytest.raises(Exception, match="stack"):
        mujoco.mj_step(m, mujoco.MjData(m))
    d = mujoco.MjData(m)
    stepper = plant._cplant.Stepper(m, d, d.qvel, [-1.0] * m.nv, [1.0] * m.nv, [0.0] * m.nv, True)
    with pytest.raises(RuntimeError, match="MuJoCo error in mj_step: .*stack"):
        stepper.period(3)
    ok = mujoco.MjModel.from_xml_string(xml.replace("48K", "10M"))  # the bindings still work after it
    mujoco.mj_step(ok, mujoco.MjData(ok))
    with pytest.raises(Exception, match="stack"):
        mujoco.mj_step(m, mujoco.MjData(m))


@needs_c
def test_bind_refuses_another_version_or_library():
    lib = sorted(Path(mujoco.__file__).parent.glob("libmujoco*"))[0]
    with pytest.raises(ImportError, match="reports"):
        plant._cplant.bind(str(lib), mujoco.mj_version() + 1)
    with pytest.raises(ImportError, match="not loaded"):
        plant._cplant.bind("/nonexistent/libmujoco.so", mujoco.mj_version())
    assert plant._cplant.bind(str(lib), mujoco.mj_version()) == mujoco.mj_version()


@needs_c
def test_run_compiled_calls_control_before_each_period_and_refuses_a_callback():
    p = plant.Plant(prepare(load_experiment("paper_cartesian"), build_scalers=False).robot)
    p.reset(np.zeros(2))
    clipped = np.zeros(10, dtype=np.int32)
    times = []

    def control():
        times.append(p.data.time)
        if len(times) == 4:
            raise KeyError("boom")

    with pytest.raises(KeyError, match="boom"):
        p.run_compiled(control, 10, 10, clipped)
    np.testing.assert_allclose(times, np.arange(4) * 10 * p.h, rtol=0, atol=1e-12)
    mujoco.set_mjcb_control(lambda m, d: None)
    try:
        with pytest.raises(RuntimeError, match="control callback is installed"):
            p.run_compiled(None, 1, 1, clipped)
    finally:
        mujoco.set_mjcb_control(None)
    with pytest.raises(TypeError, match="int32"):
        p.run_compiled(None, 10, 10, np.zeros(10))


def test_summary_says_which_loop_and_cycle_ran():
    p = prepare(load_experiment("paper_cartesian").replace(duration=0.05))
    row = summary_row(run(p, "filter", plant_loop="Python"))
    assert (row["plant_loop"], row["control_cycle"]) == ("Python", "Python")
    row = summary_row(run(p, "filter"))
    assert (row["plant_loop"], row["control_cycle"]) == (plant.IMPLEMENTATION, cycle.IMPLEMENTATION)


def test_choose_checks_its_arguments():
    assert choose("Python") == ("Python", "Python")
    with pytest.raises(ValueError, match="must be 'C', 'Python' or None"):
        choose("c")
    with pytest.raises(ValueError, match="compiled plant loop only|not available"):
        choose("Python", "C")


_FALLBACK = """
import sys, warnings
warnings.simplefilter("always")
if sys.argv[1] == "poison":
    sys.modules["atls.sim._cplant"] = None  # 'import atls.sim._cplant' raises ImportError
    sys.modules["atls.sim._ccycle"] = None
with warnings.catch_warnings(record=True) as caught:
    from atls import api  # the checks run, and warn, on first use: at the latest, the run
    from atls.experiment.summary import summary_row
    row = summary_row(api.run(api.prepare(api.load("paper_cartesian", {"experiment.duration": 0.05})), "filter"))
    import atls.sim.cycle  # a Python plant loop never uses the lean cycle: read, as .ci/run does, it warns
    atls.sim.cycle.IMPLEMENTATION
names = [w.category.__name__ for w in caught if "atls.sim._c" in str(w.message)]
print(sorted(names), row["plant_loop"], row["control_cycle"])
"""


@pytest.mark.parametrize("how, want", [
    ("poison", "['CycleFallbackWarning', 'PlantFallbackWarning'] Python Python"),
    ("pure", "[] Python Python"),
])
def test_a_fallback_is_visible(how, want):
    """Where the compiled code does not import, a warning names the module and summary.json says the
    Python code ran; ATLS_PURE_PYTHON=1 chooses the Python code without a warning."""
    env = dict(os.environ)
    env.pop("ATLS_PURE_PYTHON", None)
    if how == "pure":
        env["ATLS_PURE_PYTHON"] = "1"
    out = subprocess.run([sys.executable, "-c", _FALLBACK, how], env=env, capture_output=True, text=True,
                         check=True, cwd=REPO_ROOT)
    assert out.stdout.strip() == want, out.stderr


def test_lean_cycle_unavailable_is_refused(monkeypatch):
    monkeypatch.setattr(cycle, "_ccycle", None)
    monkeypatch.setattr(cycle, "C_CYCLE_PROBLEM", "not built here")
    with pytest.raises(RuntimeError, match="not built here"):
        cycle.LeanCycle(None, None, None, None, None, None, None, None, 1e-3)


@needs_c
def test_the_kernel_takes_its_buffers_by_name():
    """The kernel is built from named buffers (KernelBuffers), each a keyword: none by position, none left out."""
    import atls.sim._ccycle as built

    with pytest.raises(TypeError, match="positional"):
        built.Kernel(2, 3)
    with pytest.raises(TypeError, match="needs the keyword argument n_samples"):
        built.Kernel(n=2)
    assert [f.name for f in dataclasses.fields(cycle.KernelBuffers)][:3] == ["n", "n_samples", "width"]


def test_path_sample_fields_the_kernel_reads():
    """The kernel reads a PathSample by position: the layout check (on first use) covers it."""
    assert PathSample._fields[:7] == ("x", "xdot", "xddot", "r", "rdot", "bounds", "infeasible")
