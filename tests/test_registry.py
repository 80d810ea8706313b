"""The registry of laws, filters and fixtures: the configuration's kind choices, sub-sections, factories and
lists come from it, and a law added through the registry alone runs in the controller."""

import math

import numpy as np
import pytest

from powersteer.analysis import bench
from powersteer.config import Config, ConfigError, config_from_dict, load_config
from powersteer.core import registry
from powersteer.core.controller import Controller
from powersteer.core.filters import KINDS, make_filter
from powersteer.core.fixtures import make_fixture
from powersteer.core.laws import AdmittanceLaw, make_law
from powersteer.core.schema import F, Section
from powersteer.core.types import RobotState, WrenchSample


# --- a toy law, defined the way a law file defines one ------------------------------------------
class ToyParams(Section):
    gain_mps_per_n: float = F(0.01, "test: a plain proportional law", gt=0.0)


class ToyLaw(AdmittanceLaw):
    """v = gain * F on the linear axes, no rotation."""

    def __init__(self, gain: float, angular_enabled: bool) -> None:
        self.gain = gain
        self.angular_enabled = angular_enabled

    def twist_list(self, w: list[float], dt: float) -> list[float]:
        g = self.gain
        return [g * w[0], g * w[1], g * w[2], 0.0, 0.0, 0.0]


@pytest.fixture
def toy_law():
    registry.register("law", "toy", ToyParams, lambda p, angular: ToyLaw(p.gain_mps_per_n, angular), "test")
    yield
    registry.unregister("law", "toy")


def test_built_in_names_and_order():
    assert registry.names("law") == ("deadband", "sigmoid", "mass_damper")
    assert registry.names("filter") == ("none", "seed_kalman", "kalman", "kalman_steady", "butterworth", "one_euro",
                                        "butter_kalman", "scheduled")
    assert registry.names("fixture") == ("contact_halfspace", "plane", "line", "none")
    assert bench.LAWS == registry.names("law") and bench.FILTERS == registry.names("filter") == KINDS


def test_config_sub_sections_are_the_registered_params_classes():
    law_fields = Config.model_fields["law"].annotation.model_fields
    for name in registry.names("law"):
        assert law_fields[name].annotation is registry.get("law", name).params_cls
    filter_fields = Config.model_fields["filter"].annotation.model_fields
    assert [n for n in ("butterworth", "one_euro", "scheduled") if n in filter_fields] == ["butterworth", "one_euro",
                                                                                           "scheduled"]


def test_unregistered_kind_is_refused_with_the_registered_names():
    for key, known in (("law", "mass_damper"), ("filter", "butter_kalman"), ("fixture", "contact_halfspace")):
        with pytest.raises(ConfigError) as err:
            config_from_dict({key: {"kind": "wobbly"}})
        msg = str(err.value)
        assert f"{key}.kind" in msg and "wobbly" in msg and known in msg


def test_every_registered_block_builds_from_the_config():
    cfg = Config()
    for name in registry.names("filter"):
        f = make_filter(cfg.filter.model_copy(update={"kind": name}), "wrist_force", 100.0)
        f.predict(0.01)
        f.update(np.array([1.0, 2.0, 3.0]))
        assert np.all(np.isfinite(f.value))
    for name in registry.names("fixture"):
        make_fixture(cfg.fixture.model_copy(update={"kind": name}), 0.002)
    for name in registry.names("law"):
        law = make_law(cfg.law.model_copy(update={"kind": name}))
        v = law([10.0, 0, 0, 0, 0, 0], 0.002)
        assert v[0] > 0.0 and np.all(v[1:3] == 0.0)     # a 10 N push along x moves along +x only


def test_register_refuses_bad_entries():
    with pytest.raises(ValueError, match="already registered"):
        registry.register("law", "deadband", None, lambda p, a: None)
    with pytest.raises(ValueError, match="identifier"):
        registry.register("law", "two words", None, lambda p, a: None)
    with pytest.raises(ValueError, match="kind"):
        registry.register("gripper", "x", None, lambda p, a: None)
    with pytest.raises(ValueError, match="Section"):
        registry.register("law", "bad_params", dict, lambda p, a: None)  # type: ignore[arg-type]
    assert "bad_params" not in registry.names("law")


def test_toy_law_through_the_registry_alone(toy_law):
    # the config accepts the new kind; the law gets its parameter class's defaults
    cfg = load_config(overrides=["law.kind=toy"])
    assert cfg.law.kind == "toy" and "toy" in registry.names("law")
    law = make_law(cfg.law)
    assert isinstance(law, ToyLaw) and law.gain == 0.01
    # ... and runs in the controller: a steady 5 N push along base x (no probe, no gravity, the robot at home)
    cfg = config_from_dict({"law": {"kind": "toy"}, "gravity": {"model": "none"}, "filter": {"kind": "none"},
                            "fixture": {"kind": "none"}})
    ctl = Controller(cfg.controller_params())
    assert isinstance(ctl.law, ToyLaw)
    ctl.set_bias(np.zeros(6))
    assert ctl.arm()
    pose = np.array(cfg.robot.home_tcp_pose, dtype=float)
    base_R_sensor = ctl.wrist_mount.base_R_sensor_home
    push_base = np.array([5.0, 0.0, 0.0])
    # the wrist reads the push in its own frame (no torque about the sensor origin; the toy law ignores torque)
    wrench_sensor = np.concatenate([base_R_sensor.T @ push_base, np.zeros(3)])
    period = cfg.control.period_s
    cmd = None
    for k in range(200):
        t = k * period
        state = RobotState(t=t, tcp_pose=pose, tcp_twist=np.zeros(6))
        cmd = ctl.update(t, state, WrenchSample(t=t, seq=k, wrench_sensor=wrench_sensor), None)
    # v = 0.01 (m/s)/N * 5 N = 0.05 m/s along x at the grip; no rotation, so the TCP moves the same
    assert cmd.twist_base[0] == pytest.approx(0.05, rel=1e-9)
    assert math.hypot(cmd.twist_base[1], cmd.twist_base[2]) < 1e-12 and np.all(cmd.twist_base[3:] == 0.0)


def test_toy_law_is_gone_after_cleanup():
    assert "toy" not in registry.names("law")
    with pytest.raises(ConfigError, match="toy"):
        load_config(overrides=["law.kind=toy"])


LAW_FILE = '''"""A law in its own file: v = gain * F on the linear axes."""

from powersteer.core.laws.base import AdmittanceLaw
from powersteer.core.registry import register
from powersteer.core.schema import F, Section


class FileLawParams(Section):
    gain_mps_per_n: float = F(0.01, "test: a plain proportional law", gt=0.0)


class FileLaw(AdmittanceLaw):
    def __init__(self, gain, angular_enabled):
        self.gain = gain
        self.angular_enabled = angular_enabled

    def twist_list(self, w, dt):
        return [self.gain * w[0], self.gain * w[1], self.gain * w[2], 0.0, 0.0, 0.0]


register("law", "file_law", FileLawParams, lambda p, angular: FileLaw(p.gain_mps_per_n, angular), source="test")
'''

PROBE = '''
from powersteer.analysis import bench
from powersteer.config import dump_toml, load_config
from powersteer.core.laws import make_law

cfg = load_config(overrides=["law.kind=file_law", "law.file_law.gain_mps_per_n=0.02"])
law = make_law(cfg.law)
print([float(v) for v in law([5.0, -1.0, 2.0, 0.0, 0.0, 0.0], 0.002)[:3]])
print("file_law" in bench.LAWS, "[law.file_law]" in dump_toml(cfg))
'''


def test_a_law_is_one_file_in_core_laws(tmp_path):
    """A copy of the package with one more file in core/laws/: its law is a valid kind with its own TOML
    section, builds with the configured gain and is on the bench's list; nothing else was edited."""
    import shutil
    import subprocess
    import sys
    from pathlib import Path

    import powersteer

    src = tmp_path / "src"
    shutil.copytree(Path(powersteer.__file__).parent, src / "powersteer",
                    ignore=shutil.ignore_patterns("__pycache__"))
    (src / "powersteer" / "core" / "laws" / "file_law.py").write_text(LAW_FILE)
    out = subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True, timeout=120,
                         env={**__import__("os").environ, "PYTHONPATH": str(src)}, cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    lines = out.stdout.strip().splitlines()
    assert [float(x) for x in lines[0].strip("[]").split(",")] == pytest.approx([0.1, -0.02, 0.04], abs=1e-12)
    assert lines[1] == "True True"
