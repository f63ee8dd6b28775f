"""Smaller edges of the input: deeply nested TOML, names of shipped files that are paths, seeds of any
size for the particle filter."""

import pytest
from click.testing import CliRunner

import biotrack
from biotrack.cli import main
from biotrack.studies.compare import load_suite


@pytest.mark.parametrize("depth", [9, 50, 5000, 100_000])
def test_deeply_nested_toml_in_a_file_is_a_value_error(tmp_path, depth):
    path = tmp_path / "deep.toml"
    path.write_text("start = [0, 0, 0]\nx = " + "[" * depth + "]" * depth + "\n")
    with pytest.raises(ValueError, match=r"^scenario file .*nests lists or tables too deeply"):
        biotrack.load_scenario(path)


def test_deeply_nested_tables_are_a_value_error(tmp_path):
    path = tmp_path / "deep.toml"
    path.write_text("start = [0, 0, 0]\n[" + ".".join(["a"] * 3000) + "]\nb = 1\n")
    with pytest.raises(ValueError, match="too deeply"):
        biotrack.load_scenario(path)


@pytest.mark.parametrize("depth", [9, 5000, 100_000])
def test_deeply_nested_set_values_exit_2_naming_the_key(depth):
    out = CliRunner().invoke(main, ["run", "line-4", "--set", "noise.Q=" + "[" * depth + "]" * depth])
    assert out.exit_code == 2, out.output
    assert out.output.startswith("error: --set noise.Q: ") and "too deeply" in out.output
    assert "Traceback" not in out.output and len(out.output.strip().splitlines()) == 1


def test_a_deeply_nested_dotted_key_is_named():
    with pytest.raises(ValueError, match="too deeply"):
        biotrack.load_scenario("line-4", {".".join(["a"] * 20): 1})


@pytest.mark.parametrize("name", ["../suites/standard", "../scenarios/line-4", "scenarios/../line-4", "..", "./line-4"])
def test_a_shipped_name_is_a_plain_name(name):
    with pytest.raises(ValueError, match="no such shipped scenario"):
        biotrack.load_scenario(name)
    out = CliRunner().invoke(main, ["run", name])
    assert out.exit_code == 2 and "no such shipped scenario" in out.output
    with pytest.raises(ValueError, match="no such shipped suite"):
        load_suite(name.replace("suites/standard", "scenarios/line-4"))


def test_a_path_still_loads_a_file(tmp_path):
    path = tmp_path / "mine.toml"
    biotrack.load_scenario("line-4").save(path)
    assert biotrack.load_scenario(str(path)) == biotrack.load_scenario(path)


@pytest.mark.parametrize("seed", [2**64, 2**64 + 1, 2**200])
def test_the_particle_filter_takes_any_seed_as_the_other_components_do(seed):
    sc = biotrack.load_scenario("line-noise", {"filter.type": "particle", "filter.particles": 50, "T": 0.1})
    a = biotrack.simulate(sc, runs=2, seed=seed)
    b = biotrack.simulate(sc, runs=[1], seed=seed)  # run 1 alone draws as in the batch
    assert (a.estimate[1] == b.estimate[0]).all()
    assert biotrack.simulate(biotrack.load_scenario("line-noise", {"T": 0.1}), runs=2, seed=seed).runs == 2
