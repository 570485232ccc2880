"""rawfield: camera ISP and RawNeRF toolkit."""

__version__ = "0.1.0"
