"""Where models and scenarios come from: configured directories only, never elsewhere.

A request names a scenario (looked up in the scenario directories) or carries one inline; either
way every model file it mentions must resolve inside a configured model directory, so a request
cannot make the node read an arbitrary file (absolute paths, `..`, symlinks out, file:// URIs).
"""
import copy
import os
import re
from pathlib import Path

import yaml

from . import errors
from .errors import RequestError
from .schemas import validate

_SCENARIO_NAME = re.compile(r"^[A-Za-z0-9_\-]{1,100}$")
_URI_IN_URDF = re.compile(r"""filename\s*=\s*["']([^"']*)["']""")


class ModelLibrary:
    """Resolves model paths and loads scenarios from the configured directories (with a cache)."""

    def __init__(self, model_dirs, scenario_dirs):
        self.model_dirs = [Path(d).resolve() for d in model_dirs]
        self.scenario_dirs = [Path(d).resolve() for d in scenario_dirs]
        self._scenarios: dict[str, dict] = {}

    # --- scenarios -----------------------------------------------------------------------------
    def scenario_names(self) -> list[str]:
        names = set()
        for directory in self.scenario_dirs:
            if directory.is_dir():
                names.update(p.stem for p in directory.glob("*.yaml"))
        return sorted(names)

    def load_scenario(self, name: str) -> dict:
        """The scenario dict of a named scenario file, validated."""
        if not isinstance(name, str) or not _SCENARIO_NAME.match(name):
            raise RequestError(errors.UNKNOWN_SCENARIO, "scenario",
                               f"scenario name {name!r} is not a plain name ([A-Za-z0-9_-])")
        if name not in self._scenarios:
            path = self._find_scenario_file(name)
            try:
                with open(path, encoding="utf-8") as stream:
                    scenario = yaml.safe_load(stream)
            except yaml.YAMLError as exc:
                raise RequestError(errors.INVALID_SCENARIO, str(path), f"not valid YAML: {exc}")
            validate(scenario, "scenario", where=str(path))
            scenario.setdefault("name", name)
            self._scenarios[name] = scenario
        return copy.deepcopy(self._scenarios[name])

    def _find_scenario_file(self, name: str) -> Path:
        for directory in self.scenario_dirs:
            candidate = (directory / f"{name}.yaml").resolve()
            if candidate.is_file() and _inside(candidate, directory):
                return candidate
        known = ", ".join(self.scenario_names()) or "none"
        raise RequestError(errors.UNKNOWN_SCENARIO, "scenario",
                           f"unknown scenario {name!r} (known: {known})")

    # --- models --------------------------------------------------------------------------------
    def resolve_model(self, model, field: str) -> tuple[str, str, Path | None]:
        """(label, urdf_xml, base_dir) of an entity's `model`: a relative path or {"urdf": xml}."""
        if isinstance(model, dict):
            xml = model.get("urdf")
            if not isinstance(xml, str) or not xml.strip():
                raise RequestError(errors.INVALID_MODEL, field, "inline model needs a 'urdf' string")
            self._check_uris(xml, None, field)
            return "inline", xml, None
        path = self._resolve_model_path(model, field)
        xml = path.read_text(encoding="utf-8")
        self._check_uris(xml, path.parent, field)
        return str(model), xml, path.parent

    def _resolve_model_path(self, model, field: str) -> Path:
        if not isinstance(model, str) or not model:
            raise RequestError(errors.INVALID_MODEL, field, "model must be a relative file path")
        relative = Path(model)
        if relative.is_absolute() or ".." in relative.parts or "://" in model:
            raise RequestError(errors.PATH_NOT_ALLOWED, field,
                               f"model path {model!r} must be relative to a model directory, "
                               "without '..' or a URI scheme")
        for directory in self.model_dirs:
            candidate = (directory / relative).resolve()  # follows symlinks
            if candidate.is_file():
                if not _inside(candidate, directory):
                    raise RequestError(errors.PATH_NOT_ALLOWED, field,
                                       f"model {model!r} resolves outside the model directories")
                return candidate
        raise RequestError(errors.INVALID_MODEL, field,
                           f"model file {model!r} not found in the model directories")

    def _check_uris(self, xml: str, base_dir: Path | None, field: str) -> None:
        """Mesh references must stay inside the model directories."""
        for uri in _URI_IN_URDF.findall(xml):
            if uri.startswith(("file://", "package://")) or os.path.isabs(uri) or ".." in Path(uri).parts:
                raise RequestError(errors.PATH_NOT_ALLOWED, field,
                                   f"mesh reference {uri!r} is not allowed: use a path relative "
                                   "to the model file, inside the model directories")
            if base_dir is None:
                raise RequestError(errors.PATH_NOT_ALLOWED, field,
                                   f"an inline model cannot reference files ({uri!r})")
            resolved = (base_dir / uri).resolve()
            if not any(_inside(resolved, d) for d in self.model_dirs):
                raise RequestError(errors.PATH_NOT_ALLOWED, field,
                                   f"mesh reference {uri!r} resolves outside the model directories")


def _inside(path: Path, directory: Path) -> bool:
    try:
        path.resolve().relative_to(directory.resolve())
        return True
    except ValueError:
        return False
