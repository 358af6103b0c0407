"""Folders for ``mace view``'s tests: what ``mace demo`` writes for the viewer (``view.json``,
``view.npz``, the reach scene), made from real runs on a tiny budget, without the figures."""

from __future__ import annotations

from pathlib import Path

#: Per domain: the domain's settings, the methods, the tuning steps. Completion keeps 64
#: samples of 2048 points per method: the size the viewer must stay interactive at.
SETTINGS = {
    "completion": ({"draws": 64}, ("prior", "mace", "subset"), 2),
    "grasp": ({"draws": 16}, ("prior", "mace", "subset"), 2),
    "reach": (
        {"scenes": ("box",), "batches": 2, "batch_size": 256, "restarts": 1},
        ("prior", "mace", "subset"),
        2,
    ),
}


def build(domain: str, out: Path, seed: int = 0) -> Path:
    """Run the methods of ``SETTINGS[domain]`` on the domain's first held-out observation
    and write the viewer's files into ``out`` (as ``mace demo`` does); returns ``out``."""
    from mace import domains, report
    from mace.view import write_view

    settings, methods, steps = SETTINGS[domain]
    d = domains.get(domain, **settings)
    o = d.observations(1, seed=seed)[0]
    runs = d.run(o, methods, seed=seed, steps=steps)
    table = {d.label(m): d.run_metrics(r, o, seed) for m, r in runs.items()}
    timing = report.tuning_timing(runs["mace"].result)
    sched = d.schedule_for(o).replace(steps=steps)
    out.mkdir(parents=True, exist_ok=True)
    write_view(d, o, runs, out, table=table, timing=timing, schedule=sched, seed=seed)
    return out
