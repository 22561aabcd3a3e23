"""easnet-search: hardware-aware sub-network search over the EASNet stereo-matching supernet."""

from easnet_search.arch import Arch
from easnet_search.stereo import StereoTrace, normalize_image
from easnet_search.subnet import EASNetSubnet, load_subnet
from easnet_search.supernet import EASNet

__all__ = ["Arch", "EASNet", "EASNetSubnet", "StereoTrace", "load_subnet", "normalize_image"]
__version__ = "0.1.0"
