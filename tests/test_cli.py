"""The default job (`python -m dqnav`) and README's examples run and print real results."""

import pathlib
import re

import numpy as np
import pytest

from dqnav.__main__ import DEFAULT_ALGORITHMS, main

README = pathlib.Path(__file__).parent.parent / "README.md"


@pytest.mark.slow
def test_default_job_prints_an_accuracy_table_with_the_promised_orders(capsys):
    assert main(["--steps", "50", "100"]) == 0
    out = capsys.readouterr().out
    table = {}
    for line in out.splitlines():
        for name in DEFAULT_ALGORITHMS:
            if line.startswith(name):
                cols = line[len(name) :].split()  # N, H, attitude, dW_I, dW_E[, order]
                table[name, int(cols[0])] = [float(c) for c in cols[1:]]
    assert len(table) == 2 * len(DEFAULT_ALGORITHMS)
    # attitude error over a fixed time under coning + sculling: uncompensated ~H², the
    # third-order structures ~H⁴ here (their h⁴ per-step term averages out over the cone)
    assert abs(table["uncompensated k=1", 100][-1] - 2) < 0.1
    assert abs(table["lebedev k=2 (1,0,2,1)", 100][-1] - 4) < 0.1
    assert table["lebedev k=2 (1,0,2,1)", 100][1] < 1e-7 < table["uncompensated k=1", 100][1]


def test_readme_examples_run(capsys):
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), re.S)
    assert blocks
    namespace = {}
    exec(compile("\n".join(blocks), str(README), "exec"), namespace)
    traj, motion = namespace["traj"], namespace["motion"]
    np.testing.assert_allclose(traj.attitude[-1], motion.attitude(2.0), atol=1e-8)
    np.testing.assert_allclose(traj.velocity_I[-1], motion.velocity_I(2.0), atol=1e-8)
    assert [str(c) for c in namespace["r"].exact] == ["33/80", "57/80"]
