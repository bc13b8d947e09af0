"""One module per RGB-D layout; each calls :func:`~reconstruct.readers.registry.register` once.

Importing this package imports every module in it, so a new layout is one new file here.
:data:`LAYOUTS` holds them by name, in detection order.
"""
import importlib
import pkgutil

from reconstruct.readers.registry import registered

for _module in pkgutil.iter_modules(__path__):
    importlib.import_module(f"{__name__}.{_module.name}")

LAYOUTS = registered()
