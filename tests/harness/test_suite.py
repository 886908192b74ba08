"""Suite files (harness/suite.py): expansion of scenes × techniques × grids, value
syntax, and one-line errors naming the file and the key."""
from __future__ import annotations

from pathlib import Path

import pytest

from harness.suite import Case, SuiteError, case_key, expand_range, load_suite, parse_values

ROOT = Path(__file__).resolve().parents[2]


def write(tmp_path, text: str) -> Path:
    path = tmp_path / "suite.toml"
    path.write_text(text)
    return path


def test_shipped_example_suite_loads_and_expands_its_grid():
    suite = load_suite(ROOT / "suites" / "shadows.toml")
    assert (suite.size, suite.spp, suite.seeds, suite.area_samples) == (128, 32, 4, 64)
    grid = [c for c in suite.cases if c.params.get("pcf") == 3]
    assert len(grid) == 3 * 3  # slope_bias (3) × bias (3 log-spaced)
    assert sorted({c.params["bias"] for c in grid}) == pytest.approx([1e-4, 1e-3, 1e-2])
    assert len({case_key(c) for c in suite.cases}) == len(suite.cases)


def test_star_selects_every_library_scene_and_technique(tmp_path):
    from rasterizer import registry
    from scenes import library

    suite = load_suite(write(tmp_path, '[[case]]\nscenes = "*"\ntechniques = "*"\n'))
    assert len(suite.cases) == len(library()) * len(registry())
    assert (suite.size, suite.spp) == (256, 64)  # the defaults


def test_scene_files_are_relative_to_the_suite(tmp_path):
    from scenes.loader import LIBRARY_DIR

    (tmp_path / "s").mkdir()
    (tmp_path / "s" / "mine.toml").write_text((LIBRARY_DIR / "box_on_plane.toml").read_text())
    suite = load_suite(write(tmp_path, '[[case]]\nscenes = ["s/mine.toml"]\ntechniques = ["forward"]\n'))
    assert suite.cases == (Case(str((tmp_path / "s" / "mine.toml").resolve()), "forward", {}),)


def test_ranges_and_command_line_values():
    fail = lambda k, p: (_ for _ in ()).throw(ValueError(p))  # noqa: E731
    assert expand_range(0.0, 1.0, 5, False, fail) == [0.0, 0.25, 0.5, 0.75, 1.0]
    assert expand_range(64, 1024, 5, True, fail) == [64, 128, 256, 512, 1024]
    assert parse_values("0,0.001,true,pcf", fail) == [0, 0.001, True, "pcf"]
    assert parse_values("1:4:4", fail) == [1, 2, 3, 4]
    assert parse_values("0.001:0.1:3:log", fail) == pytest.approx([0.001, 0.01, 0.1])


@pytest.mark.parametrize("text, key", [
    ('[[case]]\nscenes = ["box_on_plane"]\n', "case[0].techniques"),
    ('[[case]]\nscenes = ["nope"]\ntechniques = ["forward"]\n', "case[0].scenes[0]"),
    ('[[case]]\nscenes = ["box_on_plane"]\ntechniques = ["nope"]\n', "case[0].techniques[0]"),
    ('[[case]]\nscenes = ["box_on_plane"]\ntechniques = ["shadow_map"]\n[case.grid]\nbias = []\n', "case[0].grid.bias"),
    ('[[case]]\nscenes = ["box_on_plane"]\ntechniques = ["shadow_map"]\n[case.grid]\nbiass = [1]\n', "case[0].grid"),
    ('[[case]]\nscenes = ["box_on_plane"]\ntechniques = ["shadow_map"]\nparams = { pcf = "x" }\n', "case[0].params"),
    ('[[case]]\nscenes = ["box_on_plane"]\ntechniques = ["shadow_map"]\n[case.grid]\nbias = { start = 0, stop = 1 }\n',
     "case[0].grid.bias.num"),
    ('[[case]]\nscenes = ["box_on_plane"]\ntechniques = ["shadow_map"]\n[case.grid]\npcf = { start = 1, stop = 9, num = 100000 }\n',
     "case[0].grid.pcf.num"),
    ('[suite]\nsize = 2\n[[case]]\nscenes = ["box_on_plane"]\ntechniques = ["forward"]\n', "suite.size"),
    ('[suite]\nspp = true\n[[case]]\nscenes = ["box_on_plane"]\ntechniques = ["forward"]\n', "suite.spp"),
    ('[suite]\ncolour = 1\n[[case]]\nscenes = ["box_on_plane"]\ntechniques = ["forward"]\n', "suite.colour"),
    ('[suite]\nsize = 64\n', "case"),
    ('[[case]]\nscenes = ["box_on_plane"]\ntechniques = ["forward"]\nshading = "toon"\n', "case[0].shading"),
])
def test_mistakes_name_the_file_and_the_key(tmp_path, text, key):
    path = write(tmp_path, text)
    with pytest.raises(SuiteError) as info:
        load_suite(path)
    message = str(info.value)
    assert message.startswith(f"{path}: {key}"), message
    assert "\n" not in message


def test_unreadable_and_broken_files(tmp_path):
    with pytest.raises(SuiteError, match="cannot read"):
        load_suite(tmp_path / "missing.toml")
    path = tmp_path / "bad.toml"
    path.write_bytes(b"[[case]]\nscenes = [\xff]\n")
    with pytest.raises(SuiteError, match="UTF-8"):
        load_suite(path)
    path.write_text("[[case]\n")
    with pytest.raises(SuiteError, match="not valid TOML"):
        load_suite(path)


# --- a scene is its name ------------------------------------------------------------


def test_display_name_is_the_scene_files_name_key(tmp_path):
    from harness.suite import display_name
    from scenefiles import write_scene

    assert display_name("box_on_plane") == "box_on_plane"
    assert display_name(str(write_scene(tmp_path / "a" / "scene.toml", "room_a"))) == "room_a"
    assert display_name(str(write_scene(tmp_path / "b" / "scene.toml", "room_b"))) == "room_b"


def test_a_suite_with_two_different_scenes_of_one_name_names_both_files(tmp_path):
    from scenefiles import write_scene

    a = write_scene(tmp_path / "a" / "scene.toml", "room")
    b = write_scene(tmp_path / "b" / "scene.toml", "room", box=2.0)
    copy = write_scene(tmp_path / "c" / "scene.toml", "room")  # a's content: the same scene
    ok = load_suite(write(tmp_path, '[[case]]\nscenes = ["a/scene.toml", "c/scene.toml", "a/scene.toml"]\n'
                                    'techniques = ["forward"]\n'))
    assert len(ok.cases) == 2
    path = write(tmp_path, '[[case]]\nscenes = ["a/scene.toml"]\ntechniques = ["forward"]\n'
                           '[[case]]\nscenes = ["c/scene.toml", "b/scene.toml"]\ntechniques = ["planar"]\n')
    with pytest.raises(SuiteError) as info:
        load_suite(path)
    message = str(info.value)
    assert message.startswith(f"{path}: case[1].scenes[1]: {b}: name: "), message
    assert str(a) in message and '"room"' in message and "\n" not in message


def test_a_suite_may_name_compositions_and_they_are_checked(tmp_path):
    text = ('[[case]]\nscenes = ["two_mirrors"]\ntechniques = ["mirror+shadow_volume", "mirror"]\n'
            '[case.grid]\ndepth = [1, 2]\n')
    suite = load_suite(write(tmp_path, text))
    assert [(c.technique, c.params) for c in suite.cases] == [
        ("mirror+shadow_volume", {"depth": 1}), ("mirror+shadow_volume", {"depth": 2}),
        ("mirror", {"depth": 1}), ("mirror", {"depth": 2})]
    with pytest.raises(SuiteError, match=r"case\[0\]\.techniques\[0\]: unknown technique 'shadow_volume\+mirror': "
                                         r"write the reflection provider first"):
        load_suite(write(tmp_path, '[[case]]\nscenes = ["two_mirrors"]\ntechniques = ["shadow_volume+mirror"]\n'))
    with pytest.raises(SuiteError, match=r"case\[0\]\.grid: technique 'mirror\+shadow_volume': unknown parameter 'pcf'"):
        load_suite(write(tmp_path, '[[case]]\nscenes = ["two_mirrors"]\ntechniques = ["mirror+shadow_volume"]\n'
                                   '[case.grid]\npcf = [1, 3]\n'))


def test_unique_resolves_a_composition_s_defaults():
    """depth = 2 is mirror+shadow_volume's default: given or not, one case."""
    from harness.suite import unique

    cases = unique([Case("two_mirrors", "mirror+shadow_volume", {}), Case("two_mirrors", "mirror+shadow_volume",
                                                                          {"depth": 2})])
    assert len(cases) == 1


# --- tuned parameters ----------------------------------------------------------------


def test_tuned_names_become_tuned_params_for_the_techniques_with_a_shadow_map(tmp_path):
    suite = load_suite(write(tmp_path, '[[case]]\nscenes = ["torus_self_shadow"]\n'
                                       'techniques = ["shadow_map", "shadow_volume", "mirror+shadow_map"]\n'
                                       'tuned = ["bias"]\n'
                                       '[[case]]\nscenes = ["torus_self_shadow"]\ntechniques = ["shadow_map"]\n'
                                       'params = { slope_bias = "tuned" }\n'))
    by = {(c.technique, tuple(sorted(c.params.items()))) for c in suite.cases}
    assert ("shadow_map", (("bias", "tuned"),)) in by and ("mirror+shadow_map", (("bias", "tuned"),)) in by
    assert ("shadow_volume", ()) in by
    assert ("shadow_map", (("slope_bias", "tuned"),)) in by
    assert all(c.params.get("bias") != "tuned" for c in suite.cases if c.technique == "shadow_volume")


@pytest.mark.parametrize("case,mentions", [
    ('techniques = ["shadow_volume"]\ntuned = ["bias"]\n', ["case[0].tuned", "has a shadow map"]),
    ('techniques = ["shadow_map"]\ntuned = ["pcf"]\n', ["case[0].tuned", "'pcf' cannot be tuned"]),
    ('techniques = ["shadow_map"]\ntuned = ["bias"]\nparams = { bias = 0.1 }\n', ["both tuned and set"]),
    ('techniques = ["shadow_map"]\ntuned = ["bias"]\n[case.grid]\nbias = [0.0, 0.1]\n', ["both tuned and a grid"]),
    ('techniques = ["shadow_map"]\ntuned = "bias"\n', ["case[0].tuned", "list"]),
    ('techniques = ["shadow_map"]\nparams = { pcf = "tuned" }\n', ["case[0].params", "'pcf' cannot be tuned"]),
])
def test_tuned_mistakes_name_the_key(tmp_path, case, mentions):
    path = write(tmp_path, '[[case]]\nscenes = ["torus_self_shadow"]\n' + case)
    with pytest.raises(SuiteError) as err:
        load_suite(path)
    for m in mentions:
        assert m in str(err.value), str(err.value)
