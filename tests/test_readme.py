"""The README's Python snippets run as written, in order, in one namespace."""

import re
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"


def test_the_readme_snippets_run():
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(encoding="utf-8"), flags=re.S)
    assert len(blocks) >= 4, "the README shows the environment, step 1, step 2 and the comparator"
    namespace: dict = {}
    for block in blocks:
        exec(compile(block, str(README), "exec"), namespace)  # noqa: S102
    assert len(namespace["step1"].case_base) > 0
    assert namespace["step2"].out_dir is None  # in memory: no folder left behind
    assert len(namespace["step2"].curve["returns"]) == 3  # 5 episodes of budget, 2 of them MC
    assert namespace["run"].result.episodes >= 30  # the budget is spent in whole generations
    assert namespace["run"].result.out_dir is None
