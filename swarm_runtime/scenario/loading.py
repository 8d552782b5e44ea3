"""Reading scenario files: YAML, ``--set`` overrides, validation with errors a person
reads (the file, the field, what is expected), and the resolved scenario as YAML."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml
from pydantic import ValidationError

from swarm_runtime.errors import ScenarioError
from swarm_runtime.scenario.model import Scenario

MAX_FILE_BYTES = 1 << 20  # a scenario file is a page of YAML, not a data set
MAX_PROBLEMS = 10  # an error lists at most this many problems ...
MAX_SHOWN = 80  # ... and shows at most this many characters of a wrong value


class _Loader(yaml.SafeLoader):
    """PyYAML's safe loader without aliases (``*name``): a scenario needs none, and a few
    hundred bytes of nested aliases expand into gigabytes (a "billion laughs")."""

    def compose_node(self, parent: Any, index: Any) -> Any:
        if self.check_event(yaml.AliasEvent):
            mark = self.peek_event().start_mark
            raise yaml.YAMLError(
                f"line {mark.line + 1}: YAML aliases (*name) are not supported in scenario "
                "files; write the value out"
            )
        return super().compose_node(parent, index)


def _shown(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= MAX_SHOWN else text[: MAX_SHOWN - 3] + "..."


def _format_validation(path: str, err: ValidationError) -> str:
    """One line for one problem; a summary line and one line per problem otherwise (at
    most MAX_PROBLEMS, each value shortened)."""
    items = []
    for e in err.errors():
        loc = ".".join(str(p) for p in e["loc"]) or "(top level)"
        msg = e["msg"]
        if e["type"] == "extra_forbidden":
            msg = "unknown key (check the spelling; see docs/scenarios.md for the schema)"
        got = e.get("input")
        got_s = "" if e["type"] == "missing" or isinstance(got, dict) else f" (got {_shown(got)})"
        items.append(f"{loc}: {msg}{got_s}")
    if len(items) == 1:
        return f"{path}: invalid scenario: {items[0]}"
    lines = [f"{path}: invalid scenario ({len(items)} problems)"]
    more = [f"  ... and {len(items) - MAX_PROBLEMS} more"] if len(items) > MAX_PROBLEMS else []
    return "\n".join(lines + [f"  - {item}" for item in items[:MAX_PROBLEMS]] + more)


def parse_scalar(text: str) -> Any:
    """Parse a ``--set`` value as YAML (``7`` -> int, ``0.3`` -> float, ``[1, 2]`` -> list)."""
    try:
        return yaml.load(text, Loader=_Loader)  # noqa: S506
    except yaml.YAMLError:
        return text


def apply_overrides(data: dict[str, Any], overrides: list[str], origin: str) -> dict[str, Any]:
    """Apply ``a.b=value`` overrides to a raw scenario mapping (before validation)."""
    out: dict[str, Any] = dict(data)
    for item in overrides:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise ScenarioError(f"{origin}: --set {item!r}: expected KEY=VALUE, e.g. seed=7")
        parts = key.strip().split(".")
        node = out
        for p in parts[:-1]:
            child = node.get(p)
            child = dict(child) if isinstance(child, dict) else {}
            node[p] = child
            node = child
        node[parts[-1]] = parse_scalar(value)
    return out


def scenario_from_dict(data: Any, origin: str = "<scenario>") -> Scenario:
    """Validate a raw mapping into a :class:`Scenario` or raise :class:`ScenarioError`."""
    if not isinstance(data, dict):
        kind = "empty" if data is None else f"a {type(data).__name__}"
        raise ScenarioError(f"{origin}: a scenario must be a YAML mapping of keys, got {kind}")
    try:
        return Scenario.model_validate(data)
    except ValidationError as err:
        raise ScenarioError(_format_validation(origin, err)) from None


def read_scenario_yaml(path: str | Path) -> dict[str, Any]:
    """Read a scenario file into a raw mapping; errors name the file and the line."""
    p = Path(path)
    if not p.is_file():
        raise ScenarioError(f"{p}: no such scenario file (give a path to a .yaml file)")
    try:
        if p.stat().st_size > MAX_FILE_BYTES:
            raise ScenarioError(f"{p}: {p.stat().st_size} bytes; a scenario file is at most 1 MiB")
        data = yaml.load(p.read_text(encoding="utf-8"), Loader=_Loader)  # noqa: S506
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(err, "problem", None) or str(err).splitlines()[0]
        raise ScenarioError(f"{p}: not valid YAML{where}: {problem}") from None
    except UnicodeDecodeError:
        raise ScenarioError(f"{p}: not a UTF-8 text file") from None
    if not isinstance(data, dict):
        kind = "empty" if data is None else f"a {type(data).__name__}"
        raise ScenarioError(f"{p}: a scenario must be a YAML mapping of keys, got {kind}")
    return data


def load_scenario(path: str | Path, overrides: list[str] | None = None) -> Scenario:
    """Load, override (``a.b=value``) and validate a scenario file."""
    data = read_scenario_yaml(path)
    origin = str(path)
    if overrides:
        data = apply_overrides(data, overrides, origin)
        origin = f"{path} (with --set {' '.join(overrides)})"
    return scenario_from_dict(data, origin)


def dump_scenario(scenario: Scenario) -> str:
    """The fully resolved scenario as YAML (every default written out)."""
    return yaml.safe_dump(scenario.model_dump(mode="json"), sort_keys=False)
