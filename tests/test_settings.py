"""settings.py, the one path from a [ga] table and overrides to (Settings, GAConfig, GAParams)."""

import pytest

from jaxbump.evolution import settings
from jaxbump.world.scene import GA_FIELDS, SceneError, load_scene


@pytest.fixture(scope="module")
def scene2(configs):
    return load_scene(configs / "scene2.toml")


def test_settings_hold_every_schema_key_and_every_preset_key():
    fields = set(settings.Settings._fields)
    assert set(GA_FIELDS) <= fields
    for values in settings.PRESETS.values():
        assert set(values) <= fields
    assert fields == set(GA_FIELDS) | set(settings.PRESETS["default"])


def test_every_config_field_comes_from_a_setting_or_a_rule(scene2):
    """config_of leaves no GAConfig field at its class default by accident."""
    fields = set(settings.GAConfig._fields)
    covered = (fields & set(settings.Settings._fields)) | set(settings._DERIVED) | {"devices"}
    assert covered == fields
    s = settings.of_scene(scene2, population=64, islands=4, elitism=50, variant="memetic")
    config = settings.config_of(scene2, s, devices=2)
    assert config.population == 64 and config.islands == 4 and config.devices == 2
    assert config.elitism == 64 // 4 - 1  # clipped to the island
    assert config.refine_every == s.refine_every > 0  # memetic: on
    assert settings.config_of(scene2, settings.of_scene(scene2)).refine_every == 0
    assert config.num_intermediate == scene2.intermediate


def test_presets_fill_what_the_scene_leaves_and_overrides_win(scene2):
    paper = settings.of_scene(scene2, preset="paper")
    assert paper.selection == "roulette" and paper.generations == 500
    assert settings.of_scene(scene2, preset="paper", generations=7).generations == 7
    # blocks and 2-opt belong to the keyed encoding
    mixed = settings.of_scene(scene2, encoding="paper")
    assert mixed.crossover == "one_point" and mixed.two_opt == 0


def test_resolve_checks_values_and_combinations(scene2):
    with pytest.raises(SceneError, match="option: runs"):
        settings.resolve(scene2, runs=0)
    with pytest.raises(settings.ConfigError, match="islands 3 must divide"):
        settings.resolve(scene2, population=64, islands=3)
    s, config, params = settings.resolve(scene2, crossover_rate=0.5, generations=40)
    assert float(params.crossover_rate) == 0.5 and float(params.horizon) == 40
    assert float(settings.params_of(s, horizon=9).horizon) == 9
    assert config == settings.config_of(scene2, s)


@pytest.mark.parametrize(
    "text, seeds",
    [("0-3", [0, 1, 2, 3]), ("0,3,5", [0, 3, 5]), ("0-2,7", [0, 1, 2, 7]), (" 4 ", [4])],
)
def test_seed_grammar(text, seeds):
    assert settings.parse_seeds(text) == seeds


@pytest.mark.parametrize("text", ["", "a", "3-", "-1", "1,,2"])
def test_seed_grammar_refuses(text):
    with pytest.raises(settings.SeedError):
        settings.parse_seeds(text)
