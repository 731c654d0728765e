"""rowbag: offline open-loop replay of GPS-free vineyard row navigation on field logs."""

__version__ = "0.1.0"
