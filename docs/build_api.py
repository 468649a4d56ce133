"""Build the API reference (HTML) from the docstrings with pdoc.

    python docs/build_api.py            # writes docs/api/index.html
    python docs/build_api.py -o DIR

The reference covers the user-facing modules in :data:`MODULES` (the package
namespaces and the modules a user imports); the numerical machinery (``ocp``,
``nominal``, ``ancillary``, ``discretization``), the command line and the
benchmarks are internal and left out. Any warning pdoc emits fails the build.
"""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: The modules of the API reference (also the scope of tests/test_docstrings.py);
#: ``sqp_tube.model`` and ``sqp_tube.paths`` come with ``sqp_tube`` (its ``__all__``).
MODULES = (
    "sqp_tube",
    "sqp_tube.config",
    "sqp_tube.controller",
    "sqp_tube.params",
    "sqp_tube.disturbances",
    "sqp_tube.plant",
    "sqp_tube.scenarios",
    "sqp_tube.simulation",
    "sqp_tube.records",
    "sqp_tube.metrics",
    "sqp_tube.plotting",
    "sqp_tube.progress",
    "sqp_tube.campaign",
    "sqp_tube.baselines",
    "solvers",
)


def build(output: Path) -> Path:
    """Render :data:`MODULES` into ``output``; returns ``output / "index.html"``.

    Parameters
    ----------
    output : Path
        Directory for the HTML files (created).

    Raises
    ------
    RuntimeError
        If pdoc warned (a name in ``__all__`` that does not resolve, a bad docstring…).
    """
    import pdoc
    import pdoc.render

    import sqp_tube

    # sqp_tube.simulate is imported lazily (module __getattr__), which pdoc does not follow
    for name in sqp_tube.__all__:
        setattr(sqp_tube, name, getattr(sqp_tube, name))
    pdoc.render.configure(docformat="numpy", search=True, show_source=False)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        pdoc.pdoc(*MODULES, output_directory=output)
    if caught:
        raise RuntimeError("pdoc warned:\n" + "\n".join(f"  {w.message}" for w in caught))
    return output / "index.html"


def main(argv: list[str] | None = None) -> int:
    """Command line of this script; returns the exit code.

    Parameters
    ----------
    argv : list of str, optional
        Arguments (default: ``sys.argv[1:]``).
    """
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("-o", "--output", type=Path, default=ROOT / "docs" / "api", help="output directory")
    args = parser.parse_args(argv)
    sys.path.insert(0, str(ROOT))
    try:
        index = build(args.output)
    except RuntimeError as exc:
        print(exc, file=sys.stderr)
        return 1
    print(f"API reference: {index}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
