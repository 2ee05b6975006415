"""Errors the core raises for bad input; the node turns them into service responses."""


class RequestError(Exception):
    """A request (or a scenario it names) is wrong. `code` is stable, `field` names the culprit."""

    def __init__(self, code: str, field: str, message: str):
        super().__init__(f"{field}: {message}" if field else message)
        self.code = code
        self.field = field
        self.message = message


# Error codes shared by the posture generator and the planner.
INVALID_JSON = "INVALID_JSON"
SCHEMA_VIOLATION = "SCHEMA_VIOLATION"
NOT_FINITE = "NOT_FINITE"
UNKNOWN_SCENARIO = "UNKNOWN_SCENARIO"
UNKNOWN_ENTITY = "UNKNOWN_ENTITY"
UNKNOWN_SURFACE = "UNKNOWN_SURFACE"
UNKNOWN_CONTACT = "UNKNOWN_CONTACT"
UNKNOWN_JOINT = "UNKNOWN_JOINT"
UNKNOWN_LINK = "UNKNOWN_LINK"
SURFACE_REUSED = "SURFACE_REUSED"
INVALID_MODEL = "INVALID_MODEL"
PATH_NOT_ALLOWED = "PATH_NOT_ALLOWED"
INVALID_SCENARIO = "INVALID_SCENARIO"
REQUEST_TOO_LARGE = "REQUEST_TOO_LARGE"
INTERNAL_ERROR = "INTERNAL_ERROR"
