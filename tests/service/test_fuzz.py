"""Schemathesis over the OpenAPI schema, against the ASGI app on fakes: no 500s, answers conform to the schema."""

from __future__ import annotations

import atexit
import shutil
import tempfile
from pathlib import Path

import pytest
import schemathesis
from conftest import TOKEN
from hypothesis import HealthCheck, settings
from service_fakes import make_app

pytestmark = pytest.mark.slow  # MAX_EXAMPLES generated requests per operation

MAX_EXAMPLES = 30
# schemathesis builds its test cases at collection time, from a schema loaded at import (its fixture-based
# loader does not work with this pytest), so the app and its folder are made here and removed at exit
STATE = Path(tempfile.mkdtemp(prefix="easnet-fuzz-"))
atexit.register(shutil.rmtree, STATE, True)
APP, FAKES = make_app(STATE, api_token=TOKEN, background_load=False, max_body_bytes=64 * 1024)
schema = schemathesis.openapi.from_asgi("/openapi.json", APP)


@schema.parametrize()
@settings(max_examples=MAX_EXAMPLES, deadline=None, suppress_health_check=list(HealthCheck), database=None)
def test_api_conforms_to_its_schema(case: schemathesis.Case) -> None:
    # every check but "schema-valid data is accepted": a budget nothing meets, a resolution no table has or a JSON
    # object that is no latency table are valid by the schema and rightly 422 (or 404 for unknown ids)
    case.call_and_validate(
        headers={"Authorization": f"Bearer {TOKEN}"},
        excluded_checks=[schemathesis.checks.positive_data_acceptance],
    )
