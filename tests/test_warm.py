"""A worker's sampler warm-up (kdpar.warm): it never calls the real oracle and changes no
render."""

from __future__ import annotations

import numpy as np
import pytest

from kdpar import worker
from kdpar.config import load_config
from kdpar.render import render
from kdpar.warm import warm_sampler


class Counting:
    """The oracle, counting the points it is asked for."""

    def __init__(self, oracle):
        self.inner = oracle
        self.points = 0
        self.dimensions = oracle.dimensions
        self.provides_aux = oracle.provides_aux

    def evaluate(self, points, want_aux=False):
        self.points += len(points)
        return self.inner.evaluate(points, want_aux)


@pytest.mark.parametrize("sets", [[("sampler.type", "kdpar")],
                                  [("sampler.type", "kdpar"), ("sampler.preset", "paper")],
                                  [("sampler.type", "pixel_adaptive")],
                                  [("sampler.type", "mdas")]])
def test_warm_up_calls_no_oracle_and_changes_no_image(root, sets):
    c = load_config(root / "configs/functions/moving_edge.yaml",
                    [*sets, ("image.width", 24), ("image.height", 16), ("samples.spp", 8),
                     ("executor.type", "serial")])
    before = render(c).image
    oracle, sampler = worker.worker_objects(c)
    counting = Counting(oracle)
    warm_sampler(c, sampler, counting)
    assert counting.points == 0
    assert np.array_equal(render(c).image, before)


PROBE = '''
import json
import sys

from kdpar.executors import fork_server


def probe(conn):
    from kdpar.samplers.kdpar import _kernels, _staged

    kernels = (_kernels.insert_points, _staged.stage_points, _staged.node_variance)
    conn.send([len(k.signatures) for k in kernels])


if __name__ == "__main__":
    fork_server.start(sys.argv[1] or None).join()
    ctx = fork_server.context()
    a, b = ctx.Pipe()
    p = ctx.Process(target=probe, args=(b,))
    p.start()
    print(json.dumps(a.recv()))
    p.join()
'''


@pytest.mark.parametrize("spec, loaded", [("kdpar", True), ("", False)])
def test_the_fork_server_loads_the_named_samplers_kernels(tmp_path, spec, loaded):
    """A child forked from a server started with ``sampler="kdpar"`` has kdpar's refine
    kernels before any call of its own (kdpar.warm.warm_builtin in the server); one forked
    from a server told nothing has none of them."""
    import json
    import subprocess
    import sys

    script = tmp_path / "probe.py"
    script.write_text(PROBE)
    out = subprocess.run([sys.executable, str(script), spec], capture_output=True, text=True,
                         timeout=300, check=True).stdout
    counts = json.loads(out.strip().splitlines()[-1])
    assert all(n >= 1 for n in counts) if loaded else counts == [0, 0, 0]


def test_the_fork_servers_first_start_decides():
    """One server per process, told what the first start() said: a later call (the CLI's
    early start, then RenderJob's) returns the first one's thread, and starts nothing."""
    from kdpar.executors import fork_server

    first = fork_server.start()
    assert fork_server.start("kdpar") is first
    assert fork_server.start("sobol,kdpar:paper") is first
