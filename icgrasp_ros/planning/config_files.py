"""The files generated from the planner's settings (``config.PlannerConfig``):
``config/planner.yaml`` (every parameter at its default) and the parameter table of
``docs/configuration.md``. ``python -m icgrasp_ros.planning.config_files --write`` rewrites
both; a test checks that they agree with the settings.
"""

from __future__ import annotations

import argparse
from typing import Any

from icgrasp_ros.planning.config import FIELDS, REPO

YAML_PATH = REPO / "config" / "planner.yaml"
TABLE_PATH = REPO / "docs" / "configuration.md"
TABLE_BAR = " \\| "  # a | inside a Markdown table cell
TABLE_BEGIN, TABLE_END = "<!-- parameters:begin -->", "<!-- parameters:end -->"


def _range(meta: dict, bar: str = " | ") -> str:
    """What a value may be: its choices, its range or its length ('' for any)."""
    if meta["choices"]:
        return bar.join(meta["choices"])
    if meta["lo"] is None:
        return f"{meta['length']} numbers" if meta["length"] else ""
    return f"{meta['lo']}..{meta['hi']}"


def _yaml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, tuple):
        return "[" + ", ".join(".nan" if v != v else str(v) for v in value) + "]"
    if isinstance(value, str):
        return f'"{value}"' if value == "" else value
    return str(value)


def yaml_text() -> str:
    """``config/planner.yaml``: every parameter at its default, for any node name (``/**``).
    ``context_db`` is left out, since its default is a per-user path."""
    lines = [
        "# Parameters of the planner node, generated from icgrasp_ros/planning/config.py",
        "# (python -m icgrasp_ros.planning.config_files --write). Use:",
        "#   ros2 run icgrasp_ros planner --ros-args --params-file config/planner.yaml",
        "# context_db is not set here: its default is ~/.local/state/icgrasp_ros/context.sqlite",
        "/**:",
        "  ros__parameters:",
    ]
    for name, f in FIELDS.items():
        if name == "context_db":
            continue
        allowed = _range(f.metadata)
        lines.append(
            f"    {name}: {_yaml_value(f.default)}" + (f"  # {allowed}" if allowed else "")
        )
    return "\n".join(lines) + "\n"


def markdown_table() -> str:
    """The parameter table of ``docs/configuration.md``."""
    rows = ["| parameter | default | range | unit | description |", "|---|---|---|---|---|"]
    for name, f in FIELDS.items():
        meta = f.metadata
        default = "(per-user path)" if name == "context_db" else _yaml_value(f.default)
        note = " (read-only)" if meta["read_only"] else ""
        rows.append(
            f"| `{name}` | `{default}` | {_range(meta, TABLE_BAR)} | {meta['unit']} | "
            f"{meta['description']}{note} |"
        )
    return "\n".join(rows) + "\n"


def table_in(text: str) -> str:
    """The text between the parameter-table markers of a document."""
    return text.split(TABLE_BEGIN, 1)[1].split(TABLE_END, 1)[0].strip("\n") + "\n"


def write_files() -> None:
    """Regenerate ``config/planner.yaml`` and the table in ``docs/configuration.md``."""
    YAML_PATH.write_text(yaml_text())
    doc = TABLE_PATH.read_text()
    head, rest = doc.split(TABLE_BEGIN, 1)
    tail = rest.split(TABLE_END, 1)[1]
    TABLE_PATH.write_text(f"{head}{TABLE_BEGIN}\n{markdown_table()}{TABLE_END}{tail}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="the planner's parameters, from one source")
    parser.add_argument(
        "--write",
        action="store_true",
        help="regenerate config/planner.yaml and docs/configuration.md's table",
    )
    args = parser.parse_args(argv)
    if args.write:
        write_files()
    else:
        print(markdown_table(), end="")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
