"""Helpers shared by the chapter examples: report lines, output folders, the shared data file.

Not part of the library; the examples import it from their own folder.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

#: Environment variable naming the folder with ``thesis_appendix_kirchhoff.csv``.
SHARED_DATA_ENV = "MPFEM_SHARED_DATA"
#: Environment variable switching the examples to their reduced (CI) mode.
QUICK_ENV = "MPFEM_EXAMPLES_QUICK"
THESIS_APPENDIX = "thesis_appendix_kirchhoff.csv"
REPO_ROOT = Path(__file__).resolve().parents[1]


def quick_from_env() -> bool:
    return os.environ.get(QUICK_ENV, "").strip().lower() not in ("", "0", "false", "no")


def default_out_dir(name: str) -> Path:
    return Path("mpfem-out") / name


def shared_data_file(name: str = THESIS_APPENDIX) -> Path | None:
    """``$MPFEM_SHARED_DATA/name``, else ``../shared/data/name`` relative to the repository root,
    else the copy shipped with mpfem (the thesis table); None when none exists."""
    from mpfem.post import thesis_appendix_path

    candidates = []
    if os.environ.get(SHARED_DATA_ENV):
        candidates.append(Path(os.environ[SHARED_DATA_ENV]) / name)
    candidates.append(REPO_ROOT.parent / "shared" / "data" / name)
    if name == THESIS_APPENDIX:
        candidates.append(thesis_appendix_path())
    for c in candidates:
        if c.is_file():
            return c
    return None


class Report:
    """Collects ``CHECK name: value (criterion) ok/FAILED`` lines and the checked figures."""

    def __init__(self, title: str):
        self.title = title
        self.figures: dict = {}
        self.checks: dict[str, bool] = {}
        print(f"== {title}")

    def info(self, text: str) -> None:
        print(f"   {text}")

    def check(self, name: str, ok: bool, text: str) -> bool:
        self.checks[name] = bool(ok)
        print(f"CHECK {name}: {text} {'ok' if ok else 'FAILED'}")
        return bool(ok)

    def result(self) -> dict:
        out = dict(self.figures)
        out["checks"] = dict(self.checks)
        out["all_ok"] = all(self.checks.values())
        failed = [k for k, v in self.checks.items() if not v]
        print(f"== {self.title}: {len(self.checks) - len(failed)}/{len(self.checks)} checks ok"
              + (f" (FAILED: {', '.join(failed)})" if failed else ""))
        return out


def run_main(main, name: str) -> None:
    """The ``__main__`` block of an example: quick mode from the environment, exit 1 on a failed check."""
    quick = quick_from_env()
    out = default_out_dir(name)
    out.mkdir(parents=True, exist_ok=True)
    figures = main(quick=quick, out_dir=out)
    print(f"outputs in {out.resolve()}")
    sys.exit(0 if figures.get("all_ok", False) else 1)


def pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt
