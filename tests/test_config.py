"""Config loading: defaults, overrides, user-defined bearings, and clear errors."""

import math
import subprocess
import sys

import pytest

from datagen.config import (
    ConfigError,
    build_defects,
    build_spec,
    load_config,
    output_channels,
    parse_override,
    to_toml,
)
from datagen.defects import BallDefect, InnerRaceDefect, OuterRaceDefect
from datagen.integrator import simulate


def _write(tmp_path, text):
    path = tmp_path / "run.toml"
    path.write_text(text)
    return path


def test_paper_config_builds_the_reference_case():
    spec = build_spec(load_config("configs/paper_er16k.toml"), "compound")
    assert spec.geometry.name == "ER-16K"
    assert (spec.operating.rpm, spec.operating.load) == (1750.0, 50.0)
    kinds = sorted(type(d).__name__ for d in spec.defects)
    assert kinds == ["BallDefect", "OuterRaceDefect"]
    outer = next(d for d in spec.defects if type(d).__name__ == "OuterRaceDefect")
    assert outer.angle == pytest.approx(-math.pi / 2)  # 6 o'clock


def test_overrides_use_toml_syntax_and_bare_words():
    assert parse_override("operating.rpm=1800") == ("operating", "rpm", 1800)
    assert parse_override("defects.outer.profile=smoothed") == (
        "defects.outer",
        "profile",
        "smoothed",
    )
    assert parse_override("bearing.name=6204") == ("bearing", "name", "6204")  # a text key
    config = load_config(None, ["operating.rpm=1800", "simulation.channels=['y']"])
    assert config["operating"]["rpm"] == 1800.0 and isinstance(config["operating"]["rpm"], float)
    assert output_channels(config) == ("y",)


def test_user_defined_bearing_and_hertz_override(tmp_path):
    path = _write(
        tmp_path,
        "[bearing]\nname = 'mine'\nn_balls = 10\nball_diameter = 9e-3\npitch_diameter = 46e-3\n"
        "hertz_constant = 1.2e10\n",
    )
    spec = build_spec(load_config(path), "healthy")
    assert spec.geometry.n_balls == 10 and spec.geometry.name == "mine"
    assert spec.hertz_constant == spec.contact_constant == 1.2e10


def test_resolved_config_round_trips_through_toml(tmp_path):
    config = load_config("configs/paper_er16k.toml", ["operating.load=80"])
    again = load_config(_write(tmp_path, to_toml(config)))
    assert again == config


@pytest.mark.parametrize(
    ("text", "fault", "message"),
    [
        ("[operating]\nlod = 3\n", "healthy", "unknown key operating.lod; allowed: rpm, load"),
        ("[operatin]\nrpm = 3\n", "healthy", "unknown section \\[operatin\\]"),
        ("[operating]\nrpm = 'fast'\n", "healthy", "operating.rpm must be of type float"),
        ("[operating]\nload = -5\n", "healthy", "operating.load must be .*> 0"),
        ("[defects.outer]\nwidth = 9e-3\n", "outer", "defects.outer.*smaller than the ball"),
        ("[defects.ball]\nprofile = 'sine'\n", "ball", "rectangular, smoothed"),
        ("[bearing]\nname = '6209'\n", "healthy", "unknown bearing '6209'"),
        ("[operating\nrpm = 3\n", "healthy", "malformed TOML"),
        ("", "broken", "unknown fault 'broken'; allowed: healthy, inner"),
    ],
)
def test_bad_configs_name_the_field(tmp_path, text, fault, message):
    path = _write(tmp_path, text)
    with pytest.raises(ConfigError, match=message) as error:
        build_spec(load_config(path), fault, source=str(path))
    assert str(path) in str(error.value) or fault == "broken"


def test_a_length_in_samples_sets_the_duration():
    spec = build_spec(load_config(None, ["simulation.length=4096", "simulation.fs=12000"]), "ball")
    assert simulate(spec).acceleration.shape == (2, 4096)
    with pytest.raises(ConfigError, match="simulation.length must be > 0"):
        build_spec(load_config(None, ["simulation.length=0"]), "healthy")


def test_a_config_gives_a_spec_without_loading_the_integrator():
    # running a spec is the caller's job (datagen.integrator.simulate)
    code = (
        "import sys; from datagen.config import build_spec, load_config; "
        "build_spec(load_config(None), 'compound'); sys.exit('datagen.integrator' in sys.modules)"
    )
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0


def test_bad_channels_are_named():
    with pytest.raises(ConfigError, match="defaults: simulation.channels must be .* x, y"):
        output_channels(load_config(None, ["simulation.channels=['y', 'y']"]), "defaults")


def test_defects_come_in_one_order_whatever_the_order_of_the_kinds():
    tables = load_config(None)
    tables = {kind: tables[f"defects.{kind}"] for kind in ("inner", "outer", "ball")}
    kinds = [type(d) for d in build_defects(("ball", "inner", "outer"), tables)]
    assert kinds == [OuterRaceDefect, InnerRaceDefect, BallDefect]
    assert build_defects(("outer", "ball"), tables) == build_defects(("ball", "outer"), tables)
