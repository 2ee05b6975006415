"""Where models and scenarios come from: configured directories only, never elsewhere.

A request names a scenario (looked up in the scenario directories) or carries one inline; either
way every model file it mentions must resolve inside a configured model directory, so a request
cannot make the node read an arbitrary file (absolute paths, `..`, symlinks out, file:// URIs).

Mesh references of a URDF (`<mesh filename="...">`, visual and collision) follow the same rule:

* a relative path is taken relative to the URDF file;
* `package://<pkg>/<rest>` is looked up in (1) the folders named `<pkg>` that enclose the URDF
  file inside its model directory (the ROS layout `<pkg>/urdf/robot.urdf` + `<pkg>/meshes/...`),
  then (2) `<dir>/<pkg>/<rest>` for each package directory: by default the model directories
  themselves (so a model directory holding a folder `example-robot-data` serves
  `package://example-robot-data/...`), or the `package_dirs` given, each of which must itself lie
  inside a model directory;
* whatever it resolves to (symlinks followed) must lie inside a model directory, else
  PATH_NOT_ALLOWED; `file://`, other URI schemes, absolute paths and `..` are refused outright.
  A collision mesh must exist (INVALID_MODEL otherwise); a visual mesh that is not found is left
  alone, since the posture generator never reads visual geometry.

The URDF handed on (`resolve_model`) has every resolved mesh reference replaced by the absolute
path that was checked, so Pinocchio reads exactly the vetted file and never searches
ROS_PACKAGE_PATH or other directories of its own.

Scenario files are checked when loaded: against the scenario schema, then by building their
System once (links, surfaces, contacts); errors name the file, the line and the key
(`scenario_errors.ScenarioFileError`).
"""
import copy
import re
import xml.etree.ElementTree as ET
from pathlib import Path, PurePosixPath

from . import errors
from .errors import RequestError

_SCENARIO_NAME = re.compile(r"^[A-Za-z0-9_\-]{1,100}$")
_PACKAGE_NAME = re.compile(r"^[A-Za-z0-9_.\-]+$")
_SCHEME = re.compile(r"^[A-Za-z][A-Za-z0-9+.\-]*:")


class ModelLibrary:
    """Resolves model paths and loads scenarios from the configured directories (with a cache)."""

    def __init__(self, model_dirs, scenario_dirs, package_dirs=None):
        self.model_dirs = [Path(d).resolve() for d in model_dirs]
        self.scenario_dirs = [Path(d).resolve() for d in scenario_dirs]
        if package_dirs is None:
            self.package_dirs = list(self.model_dirs)
        else:
            self.package_dirs = []
            for directory in package_dirs:
                resolved = Path(directory).resolve()
                if not any(_inside(resolved, d) for d in self.model_dirs):
                    raise RequestError(errors.PATH_NOT_ALLOWED, "package_dirs",
                                       f"package directory {str(directory)!r} is not inside "
                                       "the model directories")
                self.package_dirs.append(resolved)
        self._scenarios: dict[str, dict] = {}

    # --- scenarios -----------------------------------------------------------------------------
    def scenario_names(self) -> list[str]:
        names = set()
        for directory in self.scenario_dirs:
            if directory.is_dir():
                names.update(p.stem for p in directory.glob("*.yaml"))
        return sorted(names)

    def load_scenario(self, name: str) -> dict:
        """The scenario dict of a named scenario file, validated (schema, then semantics).

        Raises ScenarioFileError (a RequestError) naming the file, the line and the key."""
        if not isinstance(name, str) or not _SCENARIO_NAME.match(name):
            raise RequestError(errors.UNKNOWN_SCENARIO, "scenario",
                               f"scenario name {name!r} is not a plain name ([A-Za-z0-9_-])")
        if name not in self._scenarios:
            path = self._find_scenario_file(name)
            self._scenarios[name] = self.check_scenario_file(path, default_name=name)
        return copy.deepcopy(self._scenarios[name])

    def check_scenario_file(self, path, default_name=None) -> dict:
        """Read and check one scenario file (any path: this is for tools and tests; requests
        only reach files through `load_scenario`). Returns the scenario dict."""
        from .scenario_errors import ScenarioFileError, load_scenario_text, locate_error
        path = Path(path)
        try:
            text = path.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as exc:
            raise ScenarioFileError(errors.INVALID_SCENARIO, str(path), 0, "",
                                    f"cannot read: {exc}") from None
        scenario, index = load_scenario_text(text, str(path))
        if default_name is not None:
            scenario.setdefault("name", default_name)
        try:
            self.system_from_dict(scenario)  # semantics: links, surfaces, contacts, models
        except RequestError as exc:
            raise locate_error(exc, index, str(path)) from None
        return scenario

    def system_from_dict(self, scenario: dict):
        from .system import System  # system.py does not import this module; lazy for clarity
        return System(scenario, self)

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
        """(label, urdf_xml, base_dir) of an entity's `model`: a relative path or {"urdf": xml}.

        The xml returned has its mesh references replaced by the checked absolute paths."""
        if isinstance(model, dict):
            xml = model.get("urdf")
            if not isinstance(xml, str) or not xml.strip():
                raise RequestError(errors.INVALID_MODEL, field, "inline model needs a 'urdf' string")
            return "inline", self._resolve_meshes(xml, None, field), None
        path = self._resolve_model_path(model, field)
        xml = path.read_text(encoding="utf-8")
        return str(model), self._resolve_meshes(xml, path, field), path.parent

    def read_model_file(self, path, field: str) -> str:
        """The text of a file beside the models (an SRDF), by the same rules as a model path."""
        resolved = self._resolve_model_path(path, field)
        try:
            return resolved.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as exc:
            raise RequestError(errors.INVALID_MODEL, field, f"cannot read {path!r}: {exc}") from None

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

    def _resolve_meshes(self, xml: str, model_path: Path | None, field: str) -> str:
        """Check every <mesh filename> and return the xml with them made absolute."""
        try:
            root = ET.fromstring(xml)
        except ET.ParseError as exc:
            raise RequestError(errors.INVALID_MODEL, field, f"not a valid URDF (XML): {exc}")
        meshes = list(root.iter("mesh"))
        if not meshes:
            return xml
        collision = {id(m) for c in root.iter("collision") for m in c.iter("mesh")}
        for mesh in meshes:
            uri = mesh.get("filename")
            if uri is None:
                continue
            resolved = self.resolve_mesh(uri, model_path, field, required=id(mesh) in collision)
            if resolved is not None:
                mesh.set("filename", str(resolved))
        return ET.tostring(root, encoding="unicode")

    def resolve_mesh(self, uri: str, model_path: Path | None, field: str,
                     required: bool = True) -> Path | None:
        """The checked absolute path of one mesh reference (None: an optional one not found)."""
        def refuse(why):
            raise RequestError(errors.PATH_NOT_ALLOWED, field,
                               f"mesh reference {uri!r} is not allowed: {why}")

        if not uri.strip():
            raise RequestError(errors.INVALID_MODEL, field, "a <mesh> has an empty filename")
        if "\x00" in uri:
            refuse("it contains a NUL character")
        if uri.startswith("package://"):
            package, _, rest = uri[len("package://"):].partition("/")
            if not package or not _PACKAGE_NAME.match(package) or package in (".", ".."):
                refuse("package:// needs a package name")
            candidates = self._package_roots(package, model_path)
        else:
            if _SCHEME.match(uri) or uri.startswith("//"):
                refuse("use a path relative to the model file or package://<pkg>/..., inside "
                       "the model directories")
            if Path(uri).is_absolute():
                refuse("absolute paths are not allowed: use a path relative to the model file "
                       "or package://<pkg>/...")
            if model_path is None:
                refuse("an inline model can reference meshes only as package://<pkg>/... "
                       "(inside the model directories)")
            rest = uri
            candidates = [model_path.parent]
        relative = PurePosixPath(rest)
        if not rest.strip("/"):
            refuse("it names no file")
        if relative.is_absolute() or ".." in relative.parts:
            refuse("it must not contain '..' or start with '/'")
        for directory in candidates:
            try:
                target = (directory / relative).resolve()
            except (OSError, RuntimeError, ValueError) as exc:  # a symlink loop, ...
                refuse(f"it cannot be resolved ({exc})")
            if target.exists():
                if not any(_inside(target, d) for d in self.model_dirs):
                    refuse("it resolves outside the model directories")
                return target
            if not any(_inside(target, d) for d in self.model_dirs):
                refuse("it resolves outside the model directories")
        if required:
            where = ("the package directories " + ", ".join(str(c) for c in candidates)
                     if uri.startswith("package://") else str(candidates[0]))
            raise RequestError(errors.INVALID_MODEL, field,
                               f"collision mesh {uri!r} not found (looked in {where or 'none'})")
        return None

    def _package_roots(self, package: str, model_path: Path | None) -> list[Path]:
        roots = []
        if model_path is not None:
            for ancestor in model_path.parents:
                if not any(_inside(ancestor, d) for d in self.model_dirs):
                    break
                if ancestor.name == package:
                    roots.append(ancestor)
        roots.extend(d / package for d in self.package_dirs)
        return roots


def _inside(path: Path, directory: Path) -> bool:
    try:
        path.resolve().relative_to(directory.resolve())
        return True
    except ValueError:
        return False

