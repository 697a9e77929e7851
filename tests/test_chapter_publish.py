"""A chapter's output is published only when it ran to its end (runner.execute_chapter): a
failed execution leaves the last good notebook and figures byte for byte as they were, writes
its traceback to <chapter>.failed.ipynb and is reported as failed; progress bars inside the
kernel go to the runner, not into the notebook."""
import json
from pathlib import Path

from thesis_repro.app.runner import execute_chapter

CHAPTER = '''# %% [markdown]
# # Demo chapter

# %%
import os
from thesis_repro.app.figures import new_figure, save_figure
from thesis_repro.app.runner import progress
for _ in progress(range(3), desc="demo", unit="sample"):
    pass
fig, ax = new_figure()
ax.plot([1, 2, 3], [1, 4, float(os.environ.get("DEMO_Y", "9"))], "o-")
ax.set_xlabel("x [d]")
ax.set_ylabel("y [d]")
save_figure(fig, "fig_7_1", {"x": [1, 2, 3]}, dict(N=3, samples=1, scale="quick"))
if os.environ.get("DEMO_FAIL"):
    raise RuntimeError("demo failure after the figure was drawn")
'''


def test_failed_run_never_overwrites_good_output(tmp_path):
    ch = tmp_path / "chapters" / "ch7_demo.py"
    ch.parent.mkdir()
    ch.write_text(CHAPTER)
    figs = tmp_path / "figures"
    nb = figs / "ch7_demo.ipynb"
    env = {"THESIS_REPRO_FIGURES": str(figs), "THESIS_REPRO_FIGURE_CHECK": "error"}
    good = execute_chapter(ch, nb, env=env, timeout=300)
    assert good.ok, good.error
    assert sorted(good.figures) == ["fig_7_1.csv", "fig_7_1.pdf", "fig_7_1.png"]
    before = {p.name: p.read_bytes() for p in figs.iterdir()}
    text = json.dumps(json.loads(nb.read_text())["cells"])
    assert "demo:" not in text and "sample/s" not in text, "a progress bar went into the notebook"

    bad = execute_chapter(ch, nb, env={**env, "DEMO_FAIL": "1", "DEMO_Y": "5"}, timeout=300)
    assert not bad.ok and "demo failure" in bad.error
    assert bad.notebook == str(figs / "ch7_demo.failed.ipynb") and bad.figures == []
    after = {p.name: p.read_bytes() for p in figs.iterdir() if p.name != "ch7_demo.failed.ipynb"}
    assert after == before, "a failed run changed the good notebook or figure"
    assert "demo failure" in (figs / "ch7_demo.failed.ipynb").read_text()
    assert not [p for p in figs.iterdir() if p.name.startswith(".tmp-")], "staging left behind"
