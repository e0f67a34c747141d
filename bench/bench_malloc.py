"""Effect of gvfrl's allocator setting (:func:`gvfrl.malloc.keep_freed_memory`) on training speed.

Runs ``bench_gvf.py --skip-sampling``, ``bench_ddpg.py --only updates`` and ``bench_bcq.py``
(without d3rlpy) twice each, as child processes: once with the setting (as glibc environment
variables, :func:`gvfrl.malloc.glibc_env`: what the apps set with ``mallopt``) and once with
glibc's defaults (as the other benches run both of their sides), and prints one JSON line
per figure:

* ``malloc_gvf_train_steps_per_s_paper``: gvfrl's paper-sized GVF update, setting on
  (value) against off (baseline); ``..._eager_baseline``: the same for the eager baseline
  update of bench_gvf; ``..._light``: the light networks;
* ``malloc_gvf_ddpg_updates_per_s`` and ``..._sota_baseline``: GVF-DDPG, ours and the sota
  pattern;
* ``malloc_bcq_updates_per_s_psi``: gvfrl's BCQ update on psi, on against off.

The other benches run both sides with glibc's defaults, so their ratios do not include the
setting. Usage: python bench/bench_malloc.py
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

from gvfrl.malloc import glibc_env

HERE = Path(__file__).parent


def run(script: str, *args: str, default_malloc: bool) -> dict[str, dict]:
    env = dict(os.environ, OMP_NUM_THREADS="1")
    for key in glibc_env():
        env.pop(key, None)
    if not default_malloc:
        env.update(glibc_env())
    out = subprocess.run([sys.executable, str(HERE / script), *args], capture_output=True, text=True,
                         check=True, env=env).stdout
    return {r["name"]: r for r in (json.loads(x) for x in out.splitlines() if x.startswith("{"))}


def emit(name: str, on: float, off: float, unit: str = "steps/s") -> None:
    print(json.dumps({"name": name, "value": round(on, 3), "unit": unit, "baseline": round(off, 3),
                      "ratio": round(on / off, 3), "baseline_kind": "same code, glibc's default malloc"}), flush=True)


def main() -> None:
    gvf = {flag: run("bench_gvf.py", "--skip-sampling", default_malloc=flag) for flag in (False, True)}
    for label in ("paper", "light"):
        key = f"gvf_train_steps_per_s_{label}"
        emit(f"malloc_{key}", gvf[False][key]["value"], gvf[True][key]["value"])
    key = "gvf_train_steps_per_s_paper"
    emit(f"malloc_{key}_eager_baseline", gvf[False][key]["baseline"], gvf[True][key]["baseline"])
    ddpg = {flag: run("bench_ddpg.py", "--only", "updates", default_malloc=flag) for flag in (False, True)}
    key = "gvf_ddpg_updates_per_s"
    emit(f"malloc_{key}", ddpg[False][key]["value"], ddpg[True][key]["value"], "updates/s")
    emit(f"malloc_{key}_sota_baseline", ddpg[False][key]["baseline"], ddpg[True][key]["baseline"], "updates/s")
    bcq = {flag: run("bench_bcq.py", "--d3rlpy-python", "/nonexistent", default_malloc=flag) for flag in (False, True)}
    key = "bcq_updates_per_s_psi"
    emit(f"malloc_{key}", bcq[False][key]["value"], bcq[True][key]["value"], "updates/s")


if __name__ == "__main__":
    main()
