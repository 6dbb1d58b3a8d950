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
    scenario, seed = first.strip("| ").split(" | ")[0].split(", ")
    assert simulation_row(scenario, int(seed)) == first, "rerun: python -m analysis.readme_tables --write simulation"


def test_the_first_controller_row_matches_a_rerun(blocks):
    from analysis.readme_tables import controllers_table

    first = table_rows(blocks["controllers"])[0]
    assert table_rows(controllers_table(rows=1)) == [first], \
        "rerun: python -m analysis.readme_tables --write controllers"


def test_a_block_is_replaced_and_the_prose_around_it_kept():
    text = "intro\n<!-- readme_tables: x -->\nold\n<!-- /readme_tables -->\nafter\n"
    assert replace_blocks(text, {"x": "new"}) == "intro\n<!-- readme_tables: x -->\nnew\n<!-- /readme_tables -->\nafter\n"
    assert readme_blocks(text) == {"x": "old"}
