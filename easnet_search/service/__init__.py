"""The HTTP service: ``POST /subnet {device, latency_ms}`` -> the best sub-network, its weights and ONNX export.

``create_app(settings)`` builds the FastAPI app; ``easnet serve`` runs it with uvicorn.
"""

from easnet_search.service.app import create_app
from easnet_search.service.settings import Settings

__all__ = ["Settings", "create_app"]
