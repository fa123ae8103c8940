"""hopper: learn controllers that keep Raibert's planar hopper balanced (Tedrake & Seung 2002).

Citations of the form ``model.md §N`` and ``metric.md §N`` (also written ``spec/model.md``)
refer to the specification in the repository, ``docs/spec/model.md`` and ``docs/spec/metric.md``.
"""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("hopper")
except PackageNotFoundError:  # running from a source tree without installation
    __version__ = "0.0.0+unknown"
