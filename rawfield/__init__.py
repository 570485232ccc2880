"""rawfield: camera ISP and RawNeRF toolkit."""
