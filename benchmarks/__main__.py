"""``python -m benchmarks [--quick|--full] -o DIR``: the suite of :mod:`rawfield.bench` (same as ``rawfield bench``)."""

from rawfield.cli import app

if __name__ == "__main__":
    import sys

    app(["bench", *sys.argv[1:]])
