"""``python -m rawfield`` (and ``torchrun --nproc_per_node=N -m rawfield train ...``): the CLI."""

from rawfield.cli import main

main()
