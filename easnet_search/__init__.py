"""easnet-search: hardware-aware sub-network search over the EASNet stereo-matching supernet."""

from __future__ import annotations

from typing import TYPE_CHECKING

from easnet_search.arch import Arch
from easnet_search.stereo import StereoTrace, normalize_image
from easnet_search.subnet import EASNetSubnet, load_subnet
from easnet_search.supernet import EASNet

if TYPE_CHECKING:
    from easnet_search.search.find import SubnetChoice

__all__ = ["Arch", "EASNet", "EASNetSubnet", "StereoTrace", "load_subnet", "lookup_subnet", "normalize_image"]
__version__ = "0.1.0"


def lookup_subnet(
    device: str | None,
    latency_ms: float,
    resolution: str | tuple[int, int] | None = None,
    objective: str = "epe",
) -> SubnetChoice:
    """The best sub-network for ``device`` within ``latency_ms`` for a camera of ``resolution`` (``"HxW"``), least
    in ``objective`` (epe, bad3 or d1): the answer of ``easnet-search --json`` and ``POST /subnet``
    (``search.find.subnet_for``, the one rule of all three)."""
    from easnet_search.search.find import subnet_for
    from easnet_search.stereo import parse_resolution

    camera = parse_resolution(resolution) if isinstance(resolution, str) else resolution
    return subnet_for(device, latency_ms, camera, objective=objective)[0]
