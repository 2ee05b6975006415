"""JSON Schema validation against the schemas installed with contact_planning_interfaces."""
import functools
import json
import math
import os
from pathlib import Path

import jsonschema
from referencing import Registry, Resource

from . import errors
from .errors import RequestError


def schema_dir() -> Path:
    """The schemas of the source checkout when running from one, else the installed copy.

    The source tree wins because the installed schemas are copies made at build time and go
    stale when a schema is edited without rebuilding.
    """
    override = os.environ.get("CONTACT_PLANNING_SCHEMA_DIR")
    if override:
        return Path(override)
    source = Path(__file__).resolve().parents[3] / "msgs_schemas" / "schemas"
    if source.is_dir():
        return source
    from ament_index_python.packages import get_package_share_directory
    return Path(get_package_share_directory("contact_planning_interfaces")) / "schemas"


@functools.lru_cache(maxsize=None)
def _validator(name: str):
    directory = schema_dir()
    resources = []
    for path in directory.glob("*.schema.json"):
        contents = json.loads(path.read_text(encoding="utf-8"))
        resource = Resource.from_contents(contents)
        resources.append((contents.get("$id", path.name), resource))
        resources.append((path.name, resource))
    registry = Registry().with_resources(resources)
    schema = json.loads((directory / f"{name}.schema.json").read_text(encoding="utf-8"))
    return jsonschema.Draft202012Validator(schema, registry=registry)


def validate(instance, name: str, where: str = "") -> None:
    """Raise RequestError naming the first offending field (best match) when invalid."""
    _reject_non_finite(instance, where or "$")
    error = jsonschema.exceptions.best_match(_validator(name).iter_errors(instance))
    if error is not None:
        field = "/".join(str(p) for p in error.absolute_path) or "(root)"
        prefix = f"{where}: " if where else ""
        raise RequestError(errors.SCHEMA_VIOLATION, f"{prefix}{field}", error.message)


def _reject_non_finite(value, path: str) -> None:
    if isinstance(value, float) and not math.isfinite(value):
        raise RequestError(errors.NOT_FINITE, path, f"{value} is not a finite number")
    if isinstance(value, dict):
        for key, item in value.items():
            _reject_non_finite(item, f"{path}/{key}")
    elif isinstance(value, list):
        for index, item in enumerate(value):
            _reject_non_finite(item, f"{path}/{index}")
