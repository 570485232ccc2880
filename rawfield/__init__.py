"""rawfield: camera ISP and RawNeRF toolkit."""

__version__ = "0.2.0"
