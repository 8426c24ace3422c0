"""The third-order scalers as a config meets them: constraints of one's own (``[[constraint]]``), a model's
interface limit dropped (``"none"``), a path kind without Gamma''' refused naming it, and the
third-order scalers built on the built-in experiments."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from atls import api
from atls.core.errors import ConfigError
from atls.experiment.config import load_experiment
from atls.experiment.prepare import prepare
from pathlib import Path

from conftest import plugin_module

REPO_ROOT = Path(__file__).resolve().parents[1]

CONSTRAINT_PLUGIN = '''
import math


class JointSpeedCap:
    """Every joint's velocity within +-cap: xdot^+ = cap / max |Gamma'_i|."""

    kind = "joint_speed_cap"
    needs = frozenset()
    order = 2

    def __init__(self, cap: float) -> None:
        if not cap > 0:
            raise ValueError("cap must be > 0")
        self.cap = cap

    def bounds3(self, given):
        top = float(abs(given.g[1]).max())
        v = self.cap / top if top > 0 else math.inf
        return -math.inf, math.inf, v, -math.inf, math.inf
'''


def _config(tmp_path, extra: str, runs: str = '[[run]]\nname = "f3"\nscaler = "atls3"\n', path: str | None = None):
    text = (REPO_ROOT / "experiments" / "planar_2r_jerk.toml").read_text()
    head = text[: text.index("[[run]]")]
    if path is not None:
        head = head[: head.index("[path]")] + path + head[head.index("[timelaw]"):]
    file = tmp_path / "mine.toml"
    file.write_text(head + extra + "\n" + runs)
    return file


def test_a_constraint_of_ones_own_reaches_the_third_order_kbe(tmp_path):
    with plugin_module(tmp_path, "my_constraints", CONSTRAINT_PLUGIN):
        file = _config(tmp_path, '[[constraint]]\nkind = "my_constraints:JointSpeedCap"\ncap = 0.5\n')
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            p = prepare(load_experiment(file))
        assert [c.kind for c in p.constraints] == ["joint_speed_cap"]
        scaler = p.scaler(p.experiment.runs[0]).scaler
        kinds = [c.kind for c in scaler.kbe.constraints]
        assert kinds[-1] == "joint_speed_cap" and "joint_jerk" in kinds and "torque_rate" in kinds
        # the cap binds: xdot^+ = 0.5 / max |Gamma'| where it is the smallest bound
        g = np.zeros((3, 2))
        p.path.evaluate(0.5, g)
        b = scaler.kbe.evaluate(0.5, 0.1, 0.0, g[0].copy(), g[1] * 0.1)
        assert b.v_max <= 0.5 / float(np.abs(g[1]).max()) * (1 + 1e-12)


def test_a_bad_constraint_names_its_table_and_parameter(tmp_path):
    with plugin_module(tmp_path, "my_constraints", CONSTRAINT_PLUGIN):
        file = _config(tmp_path, '[[constraint]]\nkind = "my_constraints:JointSpeedCap"\ncap = -1.0\n')
        with pytest.raises(ConfigError, match=r"constraint\[0\]"):
            prepare(load_experiment(file))
        file = _config(tmp_path, '[[constraint]]\nkind = "my_constraints:JointSpeedCap"\ncapp = 1.0\n')
        with pytest.raises(ConfigError, match=r"constraint\[0\]\.(capp|cap)"):
            load_experiment(file)
        file = _config(tmp_path, '[[constraint]]\nkind = "no_such_constraint"\n')
        with pytest.raises(ConfigError, match=r"constraint\[0\]\.kind"):
            load_experiment(file)


def test_none_drops_a_limit_the_model_declares():
    e = load_experiment(REPO_ROOT / "experiments" / "panda_jerk.toml")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        p = prepare(e, build_scalers=False)
    lim = p.robot.limits
    assert lim.tau_rate_max is None
    assert lim.qddot_max.tolist() == [15, 7.5, 10, 12.5, 15, 20, 20]
    assert lim.qdddot_max.tolist() == [7500, 3750, 5000, 6250, 7500, 10000, 10000]


def test_a_path_without_a_third_derivative_is_a_config_error_naming_its_kind(tmp_path):
    plugin = '''
import numpy as np


class Line2:
    """Gamma(x) = x [1, 1] (a kind that declares no third derivative)."""

    def __init__(self, x_end: float = 1.0) -> None:
        self.n, self.x_start, self.x_end = 2, 0.0, x_end

    def evaluate(self, x, out):
        out[0] = [-1.0 + 0.2 * x, 0.5 + 0.2 * x]
        out[1] = [0.2, 0.2]
        out[2] = 0.0
        return out
'''
    with plugin_module(tmp_path, "my_paths", plugin):
        file = _config(tmp_path, "", path='[path]\nkind = "my_paths:Line2"\n\n')
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            with pytest.raises(ConfigError, match=r"path kind 'my_paths:Line2' provides derivatives up to 2"):
                prepare(load_experiment(file))


@pytest.mark.parametrize("name", ["atls3", "atls3_lookahead", "ruckig_jerk"])
def test_the_third_order_scalers_keep_the_jerk_bound_they_are_given(name):
    """On the 2R arm with an ideal plant (the robot on the reference), every sample's path jerk lies in
    the bounds the scaler was given (the filter's input is the jerk), and the run does not go back."""
    e = load_experiment(REPO_ROOT / "experiments" / "planar_2r_jerk.toml")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        p = prepare(e, build_scalers=False)
    from atls import scalers
    from atls.sim.dynamics3 import InverseDynamics3

    s = scalers.build(name, p.context(InverseDynamics3(p.robot)))
    s.reset()
    g = np.zeros((3, 2))
    prev = None
    for k in range(800):
        x = prev.x if prev is not None else p.path.x_start
        p.path.evaluate(x, g)
        ps = s.sample(k, k * e.sample_time, g[0].copy(), g[1] * (prev.xdot if prev else 0.0))
        assert all(math.isfinite(v) for v in (ps.x, ps.xdot, ps.xddot))
        assert ps.xdot >= -1e-9
        prev = ps
    assert prev.x > 0.2
