"""Config loading: defaults, overrides, user-defined bearings, and clear errors."""

import math

import pytest

from datagen.config import ConfigError, build_setup, load_config, parse_override, to_toml


def _write(tmp_path, text):
    path = tmp_path / "run.toml"
    path.write_text(text)
    return path


def test_paper_config_builds_the_reference_case():
    setup = build_setup(load_config("configs/paper_er16k.toml"), "compound")
    assert setup.geometry.name == "ER-16K"
    assert (setup.operating.rpm, setup.operating.load) == (1750.0, 50.0)
    kinds = sorted(type(d).__name__ for d in setup.defects)
    assert kinds == ["BallDefect", "OuterRaceDefect"]
    outer = next(d for d in setup.defects if type(d).__name__ == "OuterRaceDefect")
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
    assert build_setup(config, "healthy").channels == ("y",)


def test_user_defined_bearing_and_hertz_override(tmp_path):
    path = _write(
        tmp_path,
        "[bearing]\nname = 'mine'\nn_balls = 10\nball_diameter = 9e-3\npitch_diameter = 46e-3\n"
        "hertz_constant = 1.2e10\n",
    )
    setup = build_setup(load_config(path), "healthy")
    assert setup.geometry.n_balls == 10 and setup.geometry.name == "mine"
    assert setup.options["hertz_constant"] == 1.2e10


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
        build_setup(load_config(path), fault, source=str(path))
    assert str(path) in str(error.value) or fault == "broken"


def test_a_length_in_samples_sets_the_duration():
    setup = build_setup(
        load_config(None, ["simulation.length=4096", "simulation.fs=12000"]), "ball"
    )
    assert setup.run().acceleration.shape == (2, 4096)
    with pytest.raises(ConfigError, match="simulation.length must be > 0"):
        build_setup(load_config(None, ["simulation.length=0"]), "healthy")
