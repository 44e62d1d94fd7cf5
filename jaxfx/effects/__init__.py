"""Screen-space effects, one module per effect: ``blur``, ``bilateral``, ``ssao``, ``sdf``.

Import the module you need (``from jaxfx.effects import blur``); each holds a functional
core and its parameter ``equinox.Module``.
"""

__all__: list[str] = []
