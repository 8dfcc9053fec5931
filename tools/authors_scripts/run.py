#!/usr/bin/env python3
"""Run one of the authors' published simulation scripts and collect its results.

The scripts (RR.py, RRARIMATail.py, RRARIMALQR.py, Proposed.py, LQR.py from
the public repository rasikavijithasena/TailBasedControl) are fetched
separately and are never copied into this repository.  This runner

* copies DIR/SCRIPT into a fresh work directory, changing only the single line
  ``T = 1000  # 500`` into ``T = <horizon>  # horizon set by run.py``;
* creates the ``calculatedInfo/<name>/`` and ``dump/<name>/`` folders the
  script writes into, and stub ``wandb`` / ``matlab`` modules;
* runs the script in the separate authors' interpreter (--python: there is
  no default, it is the venv you built for them), with numpy's global RNG
  seeded before the script starts, and
* appends one JSON line per interpreter process to --out.

Run counts: RR.py calls ``execute`` once, simulating argv[4] runs, so it is run
as ONE process with argv[4] = --runs.  The other scripts loop
``for i in range(argv[4]): execute(i, argv)`` and every execute simulates
argv[4] runs (n*n runs in all), so they are run as --runs separate processes
with argv[4] = 1; process i gets seed --seed + i.

Usage:
    python run.py SCRIPT --src DIR --agent AGENT --num-systems M --runs N \
        --horizon T [--seed S] [--r 1] --out results.jsonl --python PYTHON
"""

import argparse
import json
import os
import re
import shlex
import subprocess
import sys
import tempfile
import time

T_LINE = "T = 1000  # 500"
SINGLE_EXECUTE = {"RR.py"}

WANDB_STUB = '''"""Stub of wandb written by tools/authors_scripts/run.py."""
import json
import os

config = {}


def init(**kw):
    config.clear()
    config.update(kw.get('config') or {})
    config['_init_kwargs'] = {k: v for k, v in kw.items() if k != 'config'}
    return None


def _default(o):
    try:
        return float(o)
    except Exception:
        return repr(o)


def log(d, *args, **kw):
    path = os.environ.get('WANDB_STUB_LOG')
    if not path:
        return
    with open(path, 'a') as fh:
        fh.write(json.dumps(dict(d), default=_default) + '\\n')


def finish(*args, **kw):
    return None
'''

KEYS = [
    ("state_cost", "mean_state_cost"),
    ("control_cost", "mean_control_cost"),
    ("var_state_cost", "var_state_cost"),
    ("var_control_cost", "var_control_cost"),
    ("avg_power", "avg_power"),
    ("avg_aoi", "avg_aoi"),
]


def patch_horizon(text, horizon):
    """Replace the one line containing T_LINE, keeping indentation and EOL."""
    lines = text.splitlines(keepends=True)
    hits = [i for i, ln in enumerate(lines) if T_LINE in ln]
    assert len(hits) == 1, f"expected exactly one {T_LINE!r} line, found {len(hits)}"
    i = hits[0]
    ln = lines[i]
    body = ln.rstrip("\r\n")
    eol = ln[len(body) :]
    indent = body[: len(body) - len(body.lstrip())]
    lines[i] = f"{indent}T = {horizon:d}  # horizon set by run.py{eol}"
    return "".join(lines)


def output_dirs(text, stem):
    """Folders the script writes into: <stem> plus any literal it names."""
    names = {stem}
    names.update(re.findall(r"(?:calculatedInfo|dump)/([A-Za-z0-9_]+)/", text))
    return sorted(names)


def make_workdir(root, src_text, script, horizon):
    os.makedirs(root, exist_ok=True) if root else None
    stem = os.path.splitext(script)[0]
    wd = tempfile.mkdtemp(prefix=f"{stem}_T{horizon:d}_", dir=root)
    copy = os.path.join(wd, script)
    with open(copy, "w", newline="") as fh:
        fh.write(patch_horizon(src_text, horizon))
    for name in output_dirs(src_text, stem):
        os.makedirs(os.path.join(wd, "calculatedInfo", name), exist_ok=True)
        os.makedirs(os.path.join(wd, "dump", name), exist_ok=True)
    with open(os.path.join(wd, "wandb.py"), "w") as fh:
        fh.write(WANDB_STUB)
    os.makedirs(os.path.join(wd, "matlab"), exist_ok=True)
    for f in ("__init__.py", "engine.py"):
        with open(os.path.join(wd, "matlab", f), "w") as fh:
            fh.write('"""Empty stub written by tools/authors_scripts/run.py."""\n')
    return wd, copy


def python_versions(py):
    code = (
        "import json, numpy, sklearn, statsmodels, mushroom_rl, sys; "
        'print(json.dumps({"python": sys.version.split()[0], '
        '"numpy": numpy.__version__, "sklearn": sklearn.__version__, '
        '"statsmodels": statsmodels.__version__, '
        '"mushroom_rl": mushroom_rl.__version__}))'
    )
    env = dict(os.environ, PYTHONWARNINGS="ignore")
    r = subprocess.run([py, "-c", code], capture_output=True, text=True, env=env)
    try:
        return json.loads(r.stdout.strip().splitlines()[-1])
    except Exception:
        return {"error": r.stderr[-500:]}


def inner_code(seed, argv):
    return (
        f"import numpy as np, runpy, sys; np.random.seed({seed:d}); sys.argv={argv!r}; "
        f"runpy.run_path({argv[0]!r}, run_name='__main__')"
    )


def outer_command(args, runs, seed):
    parts = [
        "python",
        "tools/authors_scripts/run.py",
        args.script,
        "--src",
        args.src,
        "--agent",
        args.agent,
        "--num-systems",
        str(args.num_systems),
        "--runs",
        str(runs),
        "--horizon",
        str(args.horizon),
        "--seed",
        str(seed),
        "--r",
        str(args.r),
        "--out",
        args.out,
        "--python",
        args.python,
    ]
    return " ".join(shlex.quote(p) for p in parts)


def run_process(args, src_text, seed, k, versions, runs_for_command):
    wd, copy = make_workdir(args.work_root, src_text, args.script, args.horizon)
    log_path = os.path.join(wd, "wandb_stub_log.jsonl")
    argv = [copy, os.path.abspath(args.agent), str(args.r), str(args.num_systems), str(k)]
    code = inner_code(seed, argv)
    env = dict(os.environ)
    env.update(
        OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1", WANDB_STUB_LOG=log_path, PYTHONPATH=wd
    )
    t0 = time.time()
    with open(os.path.join(wd, "stdout.txt"), "w") as so, open(os.path.join(wd, "stderr.txt"), "w") as se:
        rc = subprocess.call([args.python, "-c", code], cwd=wd, env=env, stdout=so, stderr=se)
    seconds = time.time() - t0

    logs = []
    if os.path.exists(log_path):
        with open(log_path) as fh:
            logs = [json.loads(ln) for ln in fh if ln.strip()]
    rec = {
        "script": args.script,
        "num_systems": args.num_systems,
        "horizon": args.horizon,
        "runs_in_process": k * (1 if args.script in SINGLE_EXECUTE else k),
        "executes_in_process": 1 if args.script in SINGLE_EXECUTE else k,
        "seed": seed,
        "agent": os.path.abspath(args.agent),
        "r": args.r,
    }
    for out_key, log_key in KEYS:
        vals = [d.get(log_key) for d in logs]
        rec[out_key] = vals[0] if len(vals) == 1 else (vals or None)
    rec["seconds"] = round(seconds, 2)
    rec["returncode"] = rc
    if rc != 0 or not logs:
        with open(os.path.join(wd, "stderr.txt")) as fh:
            rec["error"] = fh.read()[-3000:]
    rec["workdir"] = wd
    rec["command"] = outer_command(args, runs_for_command, seed)
    rec["inner_command"] = " ".join(shlex.quote(p) for p in [args.python, "-c", code])
    rec["inner_argv"] = argv
    rec["python_versions"] = versions
    with open(args.out, "a") as fh:
        fh.write(json.dumps(rec) + "\n")
        fh.flush()
        os.fsync(fh.fileno())

    def fmt(v):
        return f"{v:.6g}" if isinstance(v, (int, float)) else str(v)

    print(
        f"{args.script} M={args.num_systems:d} T={args.horizon:d} runs={rec['runs_in_process']:d} "
        f"seed={seed:d} rc={rc:d} {seconds:.1f}s state={fmt(rec['state_cost'])} "
        f"control={fmt(rec['control_cost'])} power={fmt(rec['avg_power'])} aoi={fmt(rec['avg_aoi'])}",
        flush=True,
    )
    return rc


def main():
    ap = argparse.ArgumentParser(description="Run one of the authors' scripts.")
    ap.add_argument("script")
    ap.add_argument("--src", required=True, help="folder holding the fetched scripts")
    ap.add_argument("--agent", required=True, help="saved MushroomRL agent")
    ap.add_argument("--num-systems", type=int, required=True)
    ap.add_argument("--runs", type=int, required=True)
    ap.add_argument("--horizon", type=int, required=True)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--r", type=int, default=1)
    ap.add_argument("--out", required=True)
    ap.add_argument(
        "--python",
        required=True,
        help="interpreter of the separate venv with the scripts' dependencies (README.md)",
    )
    ap.add_argument("--work-root", default=None, help="where the per-process work dirs go (default: system temp)")
    args = ap.parse_args()
    # The scripts run in a fresh work directory, where a relative interpreter path would name
    # another file; a bare name (looked up on PATH) stays as it is.
    if os.sep in args.python or (os.altsep and os.altsep in args.python):
        args.python = os.path.abspath(args.python)

    with open(os.path.join(args.src, args.script), newline="") as fh:
        src_text = fh.read()
    patch_horizon(src_text, args.horizon)  # fail early if the T line is not unique
    versions = python_versions(args.python)

    rcs = []
    if args.script in SINGLE_EXECUTE:
        rcs.append(run_process(args, src_text, args.seed, args.runs, versions, args.runs))
    else:
        for i in range(args.runs):
            rcs.append(run_process(args, src_text, args.seed + i, 1, versions, 1))
    sys.exit(0 if all(rc == 0 for rc in rcs) else 1)


if __name__ == "__main__":
    main()
