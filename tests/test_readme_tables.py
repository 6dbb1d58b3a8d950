"""The README's generated tables agree with the code: the cheap ones are rebuilt whole, the
simulation table's first row is rerun (a 20 s closed loop)."""

import pytest

from analysis.readme_tables import README, TABLES, readme_blocks, replace_blocks, simulation_row, table_rows


@pytest.fixture(scope="module")
def blocks():
    return readme_blocks(README.read_text())


def test_every_registered_table_has_a_block_in_the_readme(blocks):
    assert set(TABLES) <= set(blocks)


@pytest.mark.parametrize("name", ["scenarios", "channels"])
def test_the_instant_tables_match_the_code(blocks, name):
    assert blocks[name] == TABLES[name][1](), f"rerun: python -m analysis.readme_tables --write {name}"


def test_the_first_simulation_row_matches_a_rerun(blocks):
    first = table_rows(blocks["simulation"])[0]
    scenario, profile, seed = first.strip("| ").split(" | ")[0].split(", ")
    assert simulation_row(scenario, profile, int(seed)) == first, "rerun: python -m analysis.readme_tables --write simulation"


def test_the_first_controller_row_matches_a_rerun(blocks):
    from analysis.readme_tables import controllers_table

    first = table_rows(blocks["controllers"])[0]
    assert table_rows(controllers_table(rows=1)) == [first], \
        "rerun: python -m analysis.readme_tables --write controllers"


def test_a_block_is_replaced_and_the_prose_around_it_kept():
    text = "intro\n<!-- readme_tables: x -->\nold\n<!-- /readme_tables -->\nafter\n"
    assert replace_blocks(text, {"x": "new"}) == "intro\n<!-- readme_tables: x -->\nnew\n<!-- /readme_tables -->\nafter\n"
    assert readme_blocks(text) == {"x": "old"}


def test_the_first_seed_prediction_rows_match_a_rerun(blocks):
    from analysis.readme_tables import PREDICTION_SEEDS, prediction_rows

    rerun = prediction_rows(PREDICTION_SEEDS[0])
    readme = table_rows(blocks["prediction"])
    assert set(rerun) <= set(readme), "rerun: python -m analysis.readme_tables --write prediction"
    assert readme[0].startswith("| paper Table II | 1.01 cm / 1.54° | 4.16 cm / 6.03° | 9.94 cm / 13.69° |")


def _need_salsa():
    from analysis.readme_tables import SALSA

    if not (SALSA / "salsa_leader_cmu60_04_100hz.csv").is_file():
        pytest.skip(f"no CMU salsa data at {SALSA}")


def test_the_first_take_mocap_prediction_rows_match_a_rerun(blocks):
    from analysis.readme_tables import MOCAP_TAKES, mocap_prediction_rows

    _need_salsa()
    take, label = MOCAP_TAKES[0]
    assert table_rows(blocks["prediction-mocap"])[:2] == mocap_prediction_rows(take, label), \
        "rerun: python -m analysis.readme_tables --write prediction-mocap"


def test_the_first_real_take_matches_a_rerun(blocks):
    """Take 01's prediction row and its first closed loop (sim-velocity, robust) rerun."""
    from analysis.real_table import closed_loop, loops_markdown, prediction, prediction_markdown
    from analysis.salsa_corpus import corpus_missing

    if corpus_missing(["01"]):
        pytest.skip("no CMU salsa takes in ../shared")
    block = blocks["real"]
    assert table_rows(prediction_markdown([prediction("01")]))[0] in block, \
        "rerun: python -m analysis.readme_tables --write real"
    assert table_rows(loops_markdown([closed_loop("01", "sim-velocity", "robust")]))[0] in block, \
        "rerun: python -m analysis.readme_tables --write real"


def test_the_nominal_robustness_row_matches_a_rerun(blocks):
    from analysis.readme_tables import robustness_rows

    first = table_rows(blocks["robustness"])[0]
    assert robustness_rows(settings=["nominal"]) == [first], "rerun: python -m analysis.readme_tables --write robustness"


# The costlier tables, rebuilt whole (or their first row) in the slow suite (CI runs it).
@pytest.mark.slow
@pytest.mark.parametrize("name", ["simulation-seeds", "experiments", "experiments-paper", "faults"])
def test_a_costlier_table_matches_a_rerun(blocks, name):
    assert blocks[name] == TABLES[name][1](), f"rerun: python -m analysis.readme_tables --write {name}"


@pytest.mark.slow
def test_the_hold_tables_first_row_matches_a_rerun(blocks):
    from analysis.readme_tables import hold_rows

    assert hold_rows("sim-hold", forces=("none",)) == table_rows(blocks["hold"])[:1], \
        "rerun: python -m analysis.readme_tables --write hold"
