"""The wall-clock of every shipped recipe, read from the model cards: budget, hours, and the first periodic
evaluation at or above 90% success (agent-steps and hours into the run).

    python benchmarks/recipe_wallclock.py            # a markdown table (docs/benchmarks.md)
    python benchmarks/recipe_wallclock.py --json -   # the same as JSON

A card's figures are those of its run on this project's 2-core CPU (shared with other work while it trained; the
card says which machine). A fine-tuned model's hours are its own run's; its card names the model it started from.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

PRETRAINED = Path(__file__).resolve().parents[1] / "sb3_multisoc" / "pretrained"
ROWS = {"zoo entry": "entry", "budget": "budget", "wall-clock": "wall_clock",
        "first periodic evaluation >= 90%": "to_90"}


def card_rows(card: Path) -> dict[str, str]:
    """The card's table rows that :data:`ROWS` names, as ``{key: cell}``."""
    out = {}
    for line in card.read_text().splitlines():
        match = re.match(r"^\| ([^|]+?) \| (.+) \|$", line)
        if match and match.group(1) in ROWS:
            out[ROWS[match.group(1)]] = match.group(2).strip()
    return out


def recipes() -> list[dict[str, object]]:
    """One record per shipped model folder with a card."""
    records = []
    for card in sorted(PRETRAINED.glob("*/README.md")):
        rows = card_rows(card)
        entry = re.search(r"`([^`]+)`", rows.get("entry", ""))
        steps = re.match(r"([\d,]+) agent-steps", rows.get("budget", ""))
        start = re.search(r"of which ([\d,]+) in the model it started from", rows.get("budget", ""))
        hours = re.match(r"([\d.]+) h", rows.get("wall_clock", ""))
        to_90 = re.match(r"([\d,]+) agent-steps, ([\d.]+) h \(([\d.]+)%\)", rows.get("to_90", ""))
        records.append({
            "model": card.parent.name,
            "entry": entry.group(1) if entry else None,
            "agent_steps": int(steps.group(1).replace(",", "")) if steps else None,
            "started_from_steps": int(start.group(1).replace(",", "")) if start else 0,
            "hours": float(hours.group(1)) if hours else None,
            "to_90_agent_steps": int(to_90.group(1).replace(",", "")) if to_90 else None,
            "to_90_hours": float(to_90.group(2)) if to_90 else None,
            "to_90_recorded": "to_90" in rows,
        })
    return records


def markdown(records: list[dict[str, object]]) -> str:
    lines = ["| model | zoo entry | agent-steps (of which from its start model) | hours of its run | "
             "first evaluation >= 90%: agent-steps, hours into the run |", "|---|---|---|---|---|"]
    for r in records:
        steps = "-" if r["agent_steps"] is None else f"{r['agent_steps'] / 1e6:.1f}M"
        if r["started_from_steps"]:
            steps += f" ({r['started_from_steps'] / 1e6:.1f}M)"
        hours = "-" if r["hours"] is None else f"{r['hours']:.2f}"
        to_90 = ("-" if not r["to_90_recorded"] else "not reached" if r["to_90_agent_steps"] is None
                 else f"{r['to_90_agent_steps'] / 1e6:.2f}M, {r['to_90_hours']:.2f} h")
        lines.append(f"| `{r['model']}` | `{r['entry']}` | {steps} | {hours} | {to_90} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", metavar="FILE", help="write the records as JSON to FILE ('-': stdout)")
    args = parser.parse_args(argv)
    records = recipes()
    if args.json:
        text = json.dumps(records, indent=1)
        if args.json == "-":
            print(text)
        else:
            Path(args.json).write_text(text + "\n")
    else:
        print(markdown(records))
    return 0


if __name__ == "__main__":
    sys.exit(main())
