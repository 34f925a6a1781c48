"""benchmarks/recipe_wallclock.py reads every shipped card's budget, hours and time to 90%."""

from __future__ import annotations

from .helpers import ROOT, load_script


def _module():
    return load_script(ROOT / "benchmarks" / "recipe_wallclock.py", "recipe_wallclock")


def test_every_card_gives_its_entry_budget_and_hours() -> None:
    module = _module()
    records = module.recipes()
    cards = sorted((ROOT / "sb3_multisoc" / "pretrained").glob("*/README.md"))
    assert [r["model"] for r in records] == [card.parent.name for card in cards]
    for record in records:
        assert record["entry"] and record["agent_steps"], record
        assert record["started_from_steps"] < record["agent_steps"], record
        if record["to_90_agent_steps"] is not None:
            assert record["to_90_agent_steps"] <= record["agent_steps"], record
    r1h20 = next(r for r in records if r["model"] == "multisoc_r1h20_base")
    assert (r1h20["agent_steps"], r1h20["to_90_agent_steps"]) == (9_000_000, 2_000_000)
    table = module.markdown(records)
    assert table.count("\n") == len(records) + 1 and "`multisoc_r1h20_base` | `R1H20-cpu` | 9.0M |" in table
