"""Write ``tour.ipynb`` from ``tour.py`` (percent format: ``# %%`` code cells, ``# %% [markdown]``
cells of ``# `` comment lines), so that the two never drift apart. No dependency beyond the
standard library; ``tests/examples`` checks that the notebook holds the script's code.

    python examples/notebooks/build_notebook.py
"""

import json
import re
from pathlib import Path

HERE = Path(__file__).resolve().parent


def _lines(text: str) -> list[str]:
    lines = text.splitlines()
    return [line + "\n" for line in lines[:-1]] + lines[-1:]


def build(script: Path = HERE / "tour.py", notebook: Path = HERE / "tour.ipynb") -> Path:
    cells = []
    for k, chunk in enumerate(re.split(r"^# %%", script.read_text(), flags=re.M)[1:]):
        head, _, body = chunk.partition("\n")
        body = body.strip("\n")
        if head.strip() == "[markdown]":
            text = "\n".join(line[2:] if line.startswith("# ") else line.lstrip("#") for line in body.splitlines())
            cells.append({"cell_type": "markdown", "id": f"cell-{k:02d}", "metadata": {}, "source": _lines(text)})
        else:
            cells.append({"cell_type": "code", "execution_count": None, "id": f"cell-{k:02d}", "metadata": {},
                          "outputs": [], "source": _lines(body)})
    nb = {"cells": cells,
          "metadata": {"kernelspec": {"display_name": "Python 3", "language": "python", "name": "python3"},
                       "language_info": {"name": "python"}},
          "nbformat": 4, "nbformat_minor": 5}
    notebook.write_text(json.dumps(nb, indent=1, ensure_ascii=False) + "\n")
    return notebook


if __name__ == "__main__":
    print(build())
