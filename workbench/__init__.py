"""Grip Workbench: force prediction for vacuum-based granular grippers (Wacker et al., Machines 2024)."""

__version__ = "0.1.0"
