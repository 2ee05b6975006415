"""Scenario files checked with errors that name the file, the line and the key at fault.

A scenario file is read in two passes over the same text: `yaml.compose` keeps the node tree with
the line of every key (`YamlIndex`), `yaml.safe_load` gives the data. The data is then checked
against msgs_schemas/schemas/scenario.schema.json (and for NaN / infinity); an error's JSON path
(`surfaces/left_pad/mu`) is looked up in the node tree to find its line. Errors found later, while
the scenario is turned into a System (an unknown link, a surface off its link, ...), carry the
same kind of key path in their `field` and are located the same way by `locate_error`.

The raised error is a `ScenarioFileError` (a RequestError, so the nodes report it like any other)
whose field reads like a compiler's: ``<file>:<line>: <key path>``, e.g.

    /work/config/scenarios/handover.yaml:27: surfaces/panda_pad/mu: 'high' is a string,
    expected a number

From the command line, as the nodes would load them (exit status 1 if a file has an error):

    python -m posture_generator.core.scenario_errors config/scenarios/my_scenario.yaml [...]
        [--model-dir DIR ...]   (default: the config/ directory next to the scenario's)
"""
from __future__ import annotations

import math
import re

import jsonschema
import yaml

from . import errors
from .errors import RequestError
from .schemas import _validator

_NUMBER_WITH_UNIT = re.compile(r"^\s*[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?\s*[A-Za-z°%/]+")


class ScenarioFileError(RequestError):
    """A RequestError about a scenario file: `path`, `line` (1-based, 0 = unknown), `key`."""

    def __init__(self, code: str, path: str, line: int, key: str, message: str):
        location = f"{path}:{line}" if line else str(path)
        super().__init__(code, f"{location}: {key}" if key else location, message)
        self.path = str(path)
        self.line = int(line)
        self.key = key


# --------------------------------------------------------------------------------------------
# Lines of keys
# --------------------------------------------------------------------------------------------
class YamlIndex:
    """The node tree of one YAML document: line of a key path, and keys written twice."""

    def __init__(self, text: str):
        self.root = yaml.compose(text, Loader=yaml.SafeLoader)
        self.duplicates: list[tuple[list, int, int]] = []  # (key path, first line, second line)
        if self.root is not None:
            self._find_duplicates(self.root, [])

    def line(self, key_path) -> int:
        """1-based line of the deepest node on `key_path` (a key's own line when it exists)."""
        node, line = self.root, 1
        if node is None:
            return 1
        line = node.start_mark.line + 1
        for part in key_path:
            if isinstance(node, yaml.MappingNode):
                for key_node, value_node in node.value:
                    if isinstance(key_node, yaml.ScalarNode) and key_node.value == str(part):
                        line = key_node.start_mark.line + 1
                        node = value_node
                        break
                else:
                    return line
            elif isinstance(node, yaml.SequenceNode):
                try:
                    index = int(part)
                except (TypeError, ValueError):
                    return line
                if not 0 <= index < len(node.value):
                    return line
                node = node.value[index]
                line = node.start_mark.line + 1
            else:
                return line
        return line

    def _find_duplicates(self, node, path):
        if isinstance(node, yaml.MappingNode):
            seen = {}
            for key_node, value_node in node.value:
                key = key_node.value if isinstance(key_node, yaml.ScalarNode) else None
                if key is not None:
                    if key in seen:
                        self.duplicates.append((path + [key], seen[key],
                                                key_node.start_mark.line + 1))
                    else:
                        seen[key] = key_node.start_mark.line + 1
                self._find_duplicates(value_node, path + [key])
        elif isinstance(node, yaml.SequenceNode):
            for index, item in enumerate(node.value):
                self._find_duplicates(item, path + [index])


def key_of(path) -> str:
    return "/".join(str(p) for p in path) or "(root)"


# --------------------------------------------------------------------------------------------
# Reading and checking one file
# --------------------------------------------------------------------------------------------
def load_scenario_text(text: str, path: str) -> tuple[dict, YamlIndex]:
    """The scenario of a file's text, checked against the scenario schema; (data, index).

    Raises ScenarioFileError: INVALID_SCENARIO (not YAML, a key written twice, not a mapping),
    NOT_FINITE (.nan / .inf), SCHEMA_VIOLATION (missing key, wrong type, unknown key, ...).
    """
    try:
        index = YamlIndex(text)
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None) or getattr(exc, "context_mark", None)
        line = mark.line + 1 if mark is not None else 0
        problem = getattr(exc, "problem", None) or str(exc)
        raise ScenarioFileError(errors.INVALID_SCENARIO, path, line, "",
                                f"not valid YAML: {problem}") from None
    if index.duplicates:
        key_path, first, second = index.duplicates[0]
        raise ScenarioFileError(errors.INVALID_SCENARIO, path, second, key_of(key_path),
                                f"key {key_path[-1]!r} is written twice (lines {first} and "
                                f"{second}); YAML would silently keep the second")
    if not isinstance(data, dict):
        raise ScenarioFileError(errors.SCHEMA_VIOLATION, path, 1, "(root)",
                                "a scenario file must be a YAML mapping (name:, entities:, ...)")
    bad = _first_non_finite(data, [])
    if bad is not None:
        raise ScenarioFileError(errors.NOT_FINITE, path, index.line(bad), key_of(bad),
                                "not a finite number (.nan / .inf are not allowed)")
    found = list(_validator("scenario").iter_errors(data))
    if found:
        raise schema_error(jsonschema.exceptions.best_match(found), index, path, len(found))
    return data, index


def schema_error(error, index: YamlIndex, path: str, count: int = 1) -> ScenarioFileError:
    """A jsonschema error as a ScenarioFileError naming the key and its line."""
    where = list(error.absolute_path)
    more = f" ({count - 1} more problem{'s' if count > 2 else ''} in this file)" if count > 1 else ""
    if error.validator == "required" and isinstance(error.instance, dict):
        missing = [k for k in error.validator_value if k not in error.instance]
        key_path = where + missing[:1]
        parent = key_of(where) if where else "the scenario"
        return ScenarioFileError(errors.SCHEMA_VIOLATION, path, index.line(where),
                                 key_of(key_path),
                                 f"missing key {missing[0]!r} (required in {parent}){more}")
    if error.validator == "additionalProperties" and isinstance(error.instance, dict):
        allowed = set(error.schema.get("properties", {}))
        extra = [k for k in error.instance if k not in allowed]
        if extra:
            key_path = where + extra[:1]
            return ScenarioFileError(errors.SCHEMA_VIOLATION, path, index.line(key_path),
                                     key_of(key_path),
                                     f"unknown key {extra[0]!r} (allowed here: "
                                     f"{', '.join(sorted(allowed))}){more}")
    if error.validator == "type":
        expected = error.validator_value
        expected = " or ".join(expected) if isinstance(expected, list) else expected
        value = error.instance
        message = f"{value!r} is {_kind(value)}, expected {_article(expected)}"
        if isinstance(value, str) and _NUMBER_WITH_UNIT.match(value):
            message += " (write the number alone, in SI units: m, kg, N, rad)"
        return ScenarioFileError(errors.SCHEMA_VIOLATION, path, index.line(where),
                                 key_of(where), message + more)
    return ScenarioFileError(errors.SCHEMA_VIOLATION, path, index.line(where), key_of(where),
                             error.message + more)


def locate_error(exc: RequestError, index: YamlIndex, path: str) -> ScenarioFileError:
    """A RequestError whose field is a key path of the scenario, located in its file."""
    if isinstance(exc, ScenarioFileError):
        return exc
    key = exc.field or ""
    parts = [p for p in key.split("/") if p] if key and key != "(root)" else []
    return ScenarioFileError(exc.code, path, index.line(parts), key or "(root)", exc.message)


def _first_non_finite(value, path):
    if isinstance(value, float) and not math.isfinite(value):
        return path
    if isinstance(value, dict):
        for key, item in value.items():
            found = _first_non_finite(item, path + [key])
            if found is not None:
                return found
    elif isinstance(value, list):
        for i, item in enumerate(value):
            found = _first_non_finite(item, path + [i])
            if found is not None:
                return found
    return None


def _kind(value) -> str:
    if isinstance(value, bool):
        return "a boolean"
    if isinstance(value, str):
        return "a string"
    if isinstance(value, (int, float)):
        return "a number"
    if isinstance(value, dict):
        return "a mapping"
    if isinstance(value, list):
        return "a list"
    if value is None:
        return "empty (null)"
    return f"a {type(value).__name__}"


def _article(word: str) -> str:
    return {"array": "a list", "object": "a mapping", "integer": "an integer",
            "number": "a number", "string": "a string", "boolean": "a boolean",
            "null": "null"}.get(word, word)


def main(argv=None) -> int:
    """Check scenario files (see the module docstring). Prints `ok <file>` or the error (its code,
    then `<file>:<line>: <key>: <what>`); returns 1 if any file has one."""
    import argparse
    import sys
    from pathlib import Path

    from posture_generator.core.library import ModelLibrary
    parser = argparse.ArgumentParser(prog="python -m posture_generator.core.scenario_errors",
                                     description="Check scenario files (schema, links, surfaces, "
                                                 "contacts, models).")
    parser.add_argument("files", nargs="+", type=Path)
    parser.add_argument("--model-dir", action="append", type=Path, default=None,
                        help="a model directory (repeatable; default: the scenario file's "
                             "grandparent directory, e.g. config/ for config/scenarios/x.yaml)")
    args = parser.parse_args(argv)
    failed = 0
    for path in args.files:
        model_dirs = args.model_dir or [path.resolve().parent.parent]
        library = ModelLibrary(model_dirs=model_dirs, scenario_dirs=[path.resolve().parent])
        try:
            library.check_scenario_file(path, default_name=path.stem)
        except RequestError as exc:
            failed += 1
            print(f"{exc.code} {exc}", file=sys.stderr)
            continue
        print(f"ok {path}")
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
