"""The service layer's typed errors; ``handlers`` maps each to its HTTP answer, once (the service layer never
raises an HTTP error itself)."""

from __future__ import annotations


class ServiceError(Exception):
    """A request the service layer refuses; ``str(exc)`` is the message for the client."""


class TableRejected(ServiceError):
    """An upload that is not an acceptable latency table (bad name, not JSON, invalid, too large): 422."""


class UploadsUnavailable(ServiceError):
    """This server has no folder to store uploaded tables in: 403."""


class TableExists(ServiceError):
    """A table of the uploaded name exists and the upload did not ask to replace it: 409."""


class TableNotFound(ServiceError):
    """No latency table of the name asked for: 404."""


class NotCalibratable(ServiceError):
    """The table was not profiled on this machine's CPU model, so it cannot be timed here: 422."""


class CalibrationUnavailable(ServiceError):
    """This server cannot calibrate tables (no calibrator, or no upload folder to write the refit into): 503."""
