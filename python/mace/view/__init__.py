"""``mace view DIR``: a posterior in 3D, in the browser, with viser (``pip install "mace[view]"``).

:func:`open_view` reads a folder (:func:`load`: one that ``mace demo|infer`` wrote, with its
``view.json`` / ``view.npz``, or a :meth:`mace.TuneResult.save` folder) and starts a viser
server on ``127.0.0.1`` that shows it:

- completion and grasp: the observation (the cut or depth-view cloud; the finger contacts
  and their rays), the truth when it is known, and for each method (prior, MACE, subset,
  baselines) a layer that can be switched on and off, with the slider's sample, every
  sample coloured by its score, and the best sample highlighted; subset's population too;
- reach: the robot with its URDF's meshes (``viser.extras.ViserUrdf``), the obstacles, the
  target with its orientation, the end effector of every saved configuration (collision-free
  green, colliding red), the best of each batch, a slider that puts the robot in any of them,
  and the joint-space clusters of a subset population;
- a panel with the method, the scores, the diversity, the level and the timing.

:meth:`Viewer.write_html` writes a page that replays the scene with no server (viser's scene
serializer: the scene's messages embedded in viser's client page).

Nothing here imports viser until a viewer is made; a missing extra is an :class:`ImportError`
naming ``pip install "mace[view]"``.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from mace.view._data import MAX_VIEW_SAMPLES, ViewData, load, write_view
from mace.view._lod import MotionLod

__all__ = ["MAX_VIEW_SAMPLES", "ViewData", "Viewer", "load", "open_view", "write_view"]

#: What the error of a missing extra says.
INSTALL = 'pip install "mace[view]"'
LOOPBACK = ("127.0.0.1", "localhost", "::1")

_VIRIDIS = np.array(
    [[68, 1, 84], [59, 82, 139], [33, 145, 140], [94, 201, 98], [253, 231, 37]], dtype=np.float32
)
_METHOD_COLOURS = {
    "prior": (150, 150, 150),
    "mace": (31, 119, 180),
    "subset": (148, 103, 189),
    "is": (44, 160, 44),
    "best": (140, 86, 75),
    "cvae": (227, 119, 194),
}
_BEST = (255, 80, 0)
_TRUTH = (40, 170, 60)
_OBSERVED = (20, 20, 20)


def _viser() -> Any:
    try:
        import viser
    except ImportError as e:
        raise ImportError(f"mace view needs viser: {INSTALL} ({e})") from None
    return viser


def score_colours(scores: np.ndarray, lo: float | None = None, hi: float | None = None) -> Any:
    """``(n, 3)`` uint8 viridis colours of ``scores`` over ``[lo, hi]`` (default their
    range)."""
    s = np.asarray(scores, dtype=np.float32)
    lo = float(s.min()) if lo is None and len(s) else (lo or 0.0)
    hi = float(s.max()) if hi is None and len(s) else (hi or 1.0)
    t = np.clip((s - lo) / (hi - lo), 0.0, 1.0) if hi > lo else np.full_like(s, 0.5)
    x = t * (len(_VIRIDIS) - 1)
    i = np.minimum(x.astype(np.int64), len(_VIRIDIS) - 2)
    f = (x - i)[:, None]
    return ((1 - f) * _VIRIDIS[i] + f * _VIRIDIS[i + 1]).astype(np.uint8)


def _fmt(x: Any) -> str:
    if isinstance(x, list) and len(x) == 2:
        return f"{_fmt(x[0])} ± {_fmt(x[1])}"
    if x is None:
        return "—"
    if isinstance(x, (int, float)):
        return f"{x:.4g}"
    return str(x)[:40]


class Viewer:
    """A viser server showing one folder (:func:`open_view` makes one).

    Attributes:
        data: the folder's checked content.
        server: the ``viser.ViserServer``.
        url: where a browser opens it.
        ready_s: seconds from the call to the scene being built (``ready_cpu_s``: the
            process's CPU seconds in that time).
    """

    def __init__(self, data: ViewData, host: str = "127.0.0.1", port: int = 8080) -> None:
        t0, c0 = time.perf_counter(), time.process_time()
        viser = _viser()
        self.data = data
        self.server = viser.ViserServer(host=host, port=port, verbose=False)
        self.server.scene.set_up_direction("+z")
        self._gui: dict[str, Any] = {}
        self._urdf: Any = None
        self._layers: dict[str, list[str]] = {}
        self.lod = MotionLod(self.server)
        self._build()
        self.ready_s = time.perf_counter() - t0
        self.ready_cpu_s = time.process_time() - c0
        shown = "localhost" if host in ("0.0.0.0", "::") else host
        self.url = f"http://{shown}:{self.server.get_port()}"

    # ------------------------------------------------------------------ public

    def node_names(self) -> list[str]:
        """The names of the server-side scene tree's nodes."""
        return sorted(self.server.scene._handle_from_node_name)

    def layers(self) -> dict[str, list[str]]:
        """Layer name (a GUI checkbox) -> the scene nodes it switches."""
        return {k: list(x) for k, x in self._layers.items()}

    def write_html(self, path: str | Path) -> Path:
        """A self-contained page that replays the scene offline (no server; the panel's
        controls are not part of it, its text is a label in the scene)."""
        html = self.server.get_scene_serializer().as_html()
        path = Path(path)
        path.write_text(html, encoding="utf-8")
        return path

    def stop(self) -> None:
        """Stop the server."""
        self.lod.stop()
        self.server.stop()

    # ------------------------------------------------------------------ scene

    def _layer(self, name: str, nodes: list[str], visible: bool, folder: Any = None) -> None:
        self._layers[name] = nodes
        gui = self.server.gui
        with folder if folder is not None else _null():
            box = gui.add_checkbox(name, visible)

        def show(value: bool) -> None:
            for n in nodes:
                h = self.server.scene._handle_from_node_name.get(n)
                if n in self.lod.clouds:  # a big cloud: its stand-in while the camera moves
                    self.lod.show(n, value)
                elif h is not None:
                    h.visible = value

        box.on_update(lambda _: show(box.value))
        show(visible)
        self._gui[f"layer:{name}"] = box

    def _build(self) -> None:
        d = self.data
        self._panel()
        if d.domain == "reach":
            self._reach()
            sc = d.scene
            pts = [np.asarray(sc.target), np.asarray(sc.robot.base_position, dtype=np.float64)]
            pts += [p for k, p in self._ee.items()]
        else:
            self._clouds()
            pts = [a for k, a in d.arrays.items() if k in ("observation", "truth", "contacts")]
            pts += [d.arrays[f"samples.{m}"][0] for m in d.methods[:1]]
        self._aim(np.concatenate([np.asarray(p, np.float64).reshape(-1, 3) for p in pts]))
        if self.lod.clouds:  # big clouds: their stand-ins while the camera moves
            box = self.server.gui.add_checkbox("fewer points while the camera moves", True)

            @box.on_update
            def _(_: Any) -> None:
                self.lod.enabled = bool(box.value)

            self._gui["lod"] = box

    def _aim(self, points: np.ndarray) -> None:
        """Point the initial camera at ``points`` from above and to the side."""
        if not len(points):
            return
        lo, hi = points.min(axis=0), points.max(axis=0)
        centre = (lo + hi) / 2
        radius = max(float(np.linalg.norm(hi - lo)) / 2, 0.05)
        direction = np.array([1.0, -1.2, 0.9]) / np.linalg.norm([1.0, -1.2, 0.9])
        cam = self.server.initial_camera
        cam.look_at = tuple(centre)
        cam.position = tuple(centre + 2.6 * radius * direction)

    def _panel(self) -> None:
        d = self.data
        m = d.meta
        lines = [f"**mace view** · {d.domain}"]
        if m.get("observation"):
            lines.append(f"observation: {m['observation']}")
        if m.get("schedule"):
            lines.append(f"schedule: {m['schedule']}")
        if m.get("level") is not None and "level" not in str(m.get("schedule", "")):
            lines.append(f"level: {_fmt(m['level'])}")
        table = m.get("table", {})
        if isinstance(table, dict) and table:
            cols = [c for c in table if isinstance(table[c], dict)]
            metrics: list[str] = []
            for c in cols:
                metrics += [k for k in table[c] if k not in metrics]
            lines.append("\n| | " + " | ".join(cols) + " |")
            lines.append("|---" * (len(cols) + 1) + "|")
            for k in metrics[:24]:
                cells = [_fmt(table[c].get(k)) for c in cols]
                lines.append(f"| {k} | " + " | ".join(cells) + " |")
        timing = m.get("timing", {})
        if isinstance(timing, dict) and timing:
            lines.append("\ntiming: " + ", ".join(f"{k} {_fmt(x)} s" for k, x in timing.items()))
        for k, msg in (m.get("messages") or {}).items():
            if isinstance(msg, str) and msg:
                lines.append(f"\n{d.label(k)}: {msg[:300]}")
        if m.get("machine"):
            lines.append(f"\nmachine: {str(m['machine'])[:200]}")
        for note in d.notes:
            lines.append(f"\n⚠ {note}")
        self.panel_text = "  \n".join(lines)
        self._gui["panel"] = self.server.gui.add_markdown(self.panel_text)

    def _clouds(self) -> None:
        d, a, scene = self.data, self.data.arrays, self.server.scene
        size = 0.012 if d.domain == "completion" else 0.01
        if "observation" in a:
            scene.add_point_cloud(
                "/observation",
                a["observation"],
                _OBSERVED,
                point_size=size * 1.2,
                point_shape="circle",
            )
            self._layer("observation", ["/observation"], True)
        if "plane" in a:
            self._plane(a["plane"])
            self._layer("cut plane", ["/observation_plane"], False)
        if "contacts" in a:
            self._fingers(a)
            self._layer("fingers", ["/fingers/contacts", "/fingers/rays"], True)
        if "truth" in a:
            scene.add_point_cloud(
                "/truth", a["truth"], _TRUTH, point_size=size, point_shape="circle"
            )
            self._layer("truth", ["/truth"], d.domain != "grasp")
        methods = d.methods
        shown = next((m for m in methods if m != "prior"), methods[0] if methods else None)
        for m in methods:
            self._cloud_method(m, size, m == shown)

    def _plane(self, p: np.ndarray) -> None:
        n = p[:3] / max(float(np.linalg.norm(p[:3])), 1e-9)
        c = n * p[3]
        u = np.cross(n, [0.0, 0.0, 1.0] if abs(n[2]) < 0.9 else [1.0, 0.0, 0.0])
        u /= np.linalg.norm(u)
        w = np.cross(n, u)
        r = 0.6
        verts = np.array(
            [c + r * (su * u + sw * w) for su, sw in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
        )
        faces = np.array([[0, 1, 2], [0, 2, 3]])
        self.server.scene.add_mesh_simple(
            "/observation_plane",
            verts.astype(np.float32),
            faces,
            color=(255, 200, 0),
            opacity=0.3,
            side="double",
        )

    def _fingers(self, a: dict[str, np.ndarray]) -> None:
        c, dirs = a["contacts"], a["directions"]
        touched = a.get("touched", np.ones(len(c), dtype=np.float32)) > 0.5
        cols = np.where(touched[:, None], [[230, 30, 30]], [[120, 120, 120]]).astype(np.uint8)
        self.server.scene.add_point_cloud(
            "/fingers/contacts", c, cols, point_size=0.04, point_shape="circle"
        )
        length = 0.5
        seg = np.stack([c - length * dirs, c], axis=1).astype(np.float32)
        segcols = np.repeat(cols[:, None, :], 2, axis=1)
        self.server.scene.add_line_segments(
            "/fingers/rays", seg, segcols, thickness=3.0, thickness_units="screen"
        )

    def _cloud_method(self, m: str, size: float, visible: bool) -> None:
        d, a, scene, gui = self.data, self.data.arrays, self.server.scene, self.server.gui
        x, s = a[f"samples.{m}"], a[f"scores.{m}"]
        n, p = x.shape[0], x.shape[1]
        label = d.label(m)
        colours = score_colours(s)
        best = int(np.argmax(s)) if n else 0
        base = f"/{_node(m)}"
        folder = gui.add_folder(f"{label}: {n} samples", expand_by_default=visible)
        scene.add_point_cloud(
            f"{base}/sample", x[0], colours[0], point_size=size, point_shape="circle"
        )
        scene.add_point_cloud(
            f"{base}/best", x[best], _BEST, point_size=size * 1.1, point_shape="circle"
        )
        allc = np.repeat(colours, p, axis=0)
        scene.add_point_cloud(f"{base}/all", x.reshape(-1, 3), allc, point_size=size * 0.6)
        self.lod.add(f"{base}/all", x.reshape(-1, 3), allc, size * 0.6)
        self._layer(label, [f"{base}/sample"], visible, folder)
        self._layer(f"{label} best (score {s[best]:.3f})", [f"{base}/best"], False, folder)
        self._layer(f"{label} all {n}, coloured by score", [f"{base}/all"], False, folder)
        with folder:
            slider = gui.add_slider(f"{label} sample", 0, max(n - 1, 0), 1, 0)
            info = gui.add_markdown(_sample_line(s, 0, best))

        @slider.on_update
        def _(_: Any) -> None:
            i = int(slider.value)
            h = scene._handle_from_node_name[f"{base}/sample"]
            h.points = x[i]
            h.colors = colours[i]
            info.content = _sample_line(s, i, best)

        self._gui[f"slider:{m}"] = slider
        pk = f"population.{m}"
        if pk in a:
            pop, ps = a[pk], a[f"population_scores.{m}"]
            k = min(len(pop), MAX_VIEW_SAMPLES)
            pc = np.repeat(score_colours(ps[:k]), pop.shape[1], axis=0)
            scene.add_point_cloud(
                f"{base}/population", pop[:k].reshape(-1, 3), pc, point_size=size * 0.6
            )
            self.lod.add(f"{base}/population", pop[:k].reshape(-1, 3), pc, size * 0.6)
            self._layer(f"{label} population ({len(pop)})", [f"{base}/population"], False, folder)

    # ------------------------------------------------------------------ reach

    def _reach(self) -> None:
        d, scene, gui = self.data, self.server.scene, self.server.gui
        sc = d.scene
        robot = sc.robot
        if sc.floor:
            scene.add_grid("/floor", width=2.0, height=2.0, cell_size=0.1, section_size=0.5)
        for i, o in enumerate(sc.obstacles):
            _obstacle(scene, f"/obstacles/o{i}", o)
        self._layer("obstacles", [f"/obstacles/o{i}" for i in range(len(sc.obstacles))], True)
        t = np.asarray(sc.target, dtype=np.float32)
        if sc.orientation is not None:
            x, y, z, w = (float(v) for v in sc.orientation)
            scene.add_frame(
                "/target", axes_length=0.08, axes_radius=0.005, position=t, wxyz=(w, x, y, z)
            )
        else:
            scene.add_icosphere("/target", radius=0.015, color=(255, 0, 0), position=t)
        self._layer("target", ["/target"], True)
        self._robot(robot)
        self._configs: dict[str, dict[str, Any]] = {}
        self._ee: dict[str, np.ndarray] = {}
        for m in d.methods:
            self._reach_method(m, robot)
        options = [k for k, x in self._configs.items() if len(x["q"])]
        if not options:
            d.notes.append("no configuration to show")
            return
        pick = gui.add_dropdown("configurations", options, initial_value=options[0])
        slider = gui.add_slider(
            "configuration", 0, max(len(self._configs[options[0]]["q"]) - 1, 0), 1, 0
        )
        info = gui.add_markdown("")

        def show() -> None:
            c = self._configs[pick.value]
            i = min(int(slider.value), len(c["q"]) - 1)
            self._pose(c["q"][i])
            info.content = c["info"][i]

        @pick.on_update
        def _(_: Any) -> None:
            slider.max = max(len(self._configs[pick.value]["q"]) - 1, 0)
            slider.value = 0
            show()

        slider.on_update(lambda _: show())
        show()
        self._gui["pick"] = pick
        self._gui["slider"] = slider

    def _robot(self, robot: Any) -> None:
        from viser.extras import ViserUrdf

        try:
            import yourdfpy
        except ImportError as e:
            raise ImportError(f"mace view needs yourdfpy for the robot: {INSTALL} ({e})") from None
        from mace import _files

        _files.check_regular(robot.urdf_path, _files.MAX_DOCUMENT_BYTES)
        urdf = yourdfpy.URDF.load(
            str(robot.urdf_path),
            build_scene_graph=True,
            load_meshes=True,
            build_collision_scene_graph=False,
            load_collision_meshes=False,
            # package://, relative and ROS-layout names, resolved as mace's robot does
            filename_handler=lambda fname: str(robot._mesh_path(fname)),
        )
        _plain_colours(urdf.scene)
        self.server.scene.add_frame(
            "/robot", show_axes=False, position=np.asarray(robot.base_position, dtype=np.float32)
        )
        self._urdf = ViserUrdf(self.server, urdf, root_node_name="/robot")
        names = list(self._urdf.get_actuated_joint_names())
        held = dict(getattr(robot, "held_values", {}) or {})
        index = {n: i for i, n in enumerate(robot.joint_names)}
        self._joint_map = [(index.get(n), float(held.get(n, 0.0))) for n in names]
        robot_nodes = [
            n for n in self.server.scene._handle_from_node_name if n.startswith("/robot/")
        ]
        self._layer("robot", robot_nodes, True)

    def _pose(self, q: np.ndarray) -> None:
        cfg = np.array([q[i] if i is not None else h for i, h in self._joint_map])
        self._urdf.update_cfg(cfg)

    def _reach_method(self, m: str, robot: Any) -> None:
        d, a, scene = self.data, self.data.arrays, self.server.scene
        q, s = a[f"samples.{m}"].astype(np.float64), a[f"scores.{m}"]
        if q.shape[1] != robot.dof:
            d.notes.append(f"{m}: {q.shape[1]} joints saved, the robot has {robot.dof}")
            return
        label = d.label(m)
        base = f"/{_node(m)}"
        ee = np.asarray(robot.ee(q), dtype=np.float32).reshape(-1, 3)
        self._ee[m] = ee[s > 0] if (s > 0).any() else ee[:1]
        free = s > 0
        nodes = []
        if free.any():
            scene.add_point_cloud(f"{base}/free", ee[free], (40, 180, 60), point_size=0.008)
            nodes.append(f"{base}/free")
        if (~free).any():
            scene.add_point_cloud(f"{base}/colliding", ee[~free], (220, 40, 40), point_size=0.006)
            nodes.append(f"{base}/colliding")
        self._layer(
            f"{label}: {int(free.sum())} free, {int((~free).sum())} colliding", nodes, m != "prior"
        )
        order = np.argsort(-s, kind="stable")
        fq, fs = q[order][free[order]], s[order][free[order]]
        cq, cs = q[order][~free[order]], s[order][~free[order]]
        self._configs[f"{label} collision-free"] = _configs(fq, fs, "collision-free")
        self._configs[f"{label} colliding"] = _configs(cq, cs, "colliding")
        bk = f"best.{m}"
        if bk in a:
            bq = a[bk].astype(np.float64)
            bq = bq[np.all(np.isfinite(bq), axis=1)]
            if len(bq):
                scene.add_point_cloud(
                    f"{base}/best",
                    np.asarray(robot.ee(bq), np.float32).reshape(-1, 3),
                    _BEST,
                    point_size=0.02,
                    point_shape="circle",
                )
                self._layer(f"{label}: best of each batch ({len(bq)})", [f"{base}/best"], True)
                self._configs[f"{label} best of each batch"] = _configs(bq, None, "best of a batch")
        pk = f"population.{m}"
        if pk in a:
            pq = a[pk].astype(np.float64)
            labels, leaders = joint_clusters(pq)
            rng = np.random.default_rng(0)
            palette = rng.integers(40, 255, size=(len(leaders), 3)).astype(np.uint8)
            pee = np.asarray(robot.ee(pq), np.float32).reshape(-1, 3)
            scene.add_point_cloud(f"{base}/clusters", pee, palette[labels], point_size=0.012)
            self._layer(
                f"{label} population: {len(leaders)} joint-space clusters",
                [f"{base}/clusters"],
                True,
            )
            c = _configs(pq[leaders], None, "cluster leader")
            c["info"] = [
                f"cluster {k + 1} of {len(leaders)}: {int((labels == k).sum())} configurations"
                for k in range(len(leaders))
            ]
            self._configs[f"{label} cluster leaders"] = c


def _plain_colours(scene: Any) -> None:
    """Give textured meshes their material's main colour: viser would otherwise encode every
    texture as a PNG inside a GLB (seconds for the Panda's meshes)."""
    import trimesh

    for mesh in scene.geometry.values():
        visual = getattr(mesh, "visual", None)
        if getattr(visual, "kind", None) != "texture":
            continue
        colour = getattr(getattr(visual, "material", None), "main_color", None)
        if colour is None:
            colour = (180, 180, 180, 255)
        mesh.visual = trimesh.visual.ColorVisuals(mesh, face_colors=np.asarray(colour, np.uint8))


def joint_clusters(q: np.ndarray, radius: float | None = None) -> tuple[np.ndarray, list[int]]:
    """Greedy leader clustering in joint space, as :func:`mace.metrics.cluster_leaders`
    counts (radius :data:`~mace.metrics.CLUSTER_RADIUS`): each configuration's
    cluster and the leaders' indices."""
    from mace.metrics import CLUSTER_RADIUS
    from mace.metrics import cluster_leaders as _cluster_leaders

    r = CLUSTER_RADIUS if radius is None else radius
    leaders = _cluster_leaders(q, r) if len(q) else []
    if not leaders:
        return np.zeros(0, dtype=np.int64), []
    dist = np.linalg.norm(q[:, None, :] - q[leaders][None, :, :], axis=2)
    covered = dist <= r
    # the first leader that covers it, as the greedy pass assigns
    labels = np.where(covered.any(axis=1), covered.argmax(axis=1), dist.argmin(axis=1))
    return labels.astype(np.int64), leaders


def _configs(q: np.ndarray, s: np.ndarray | None, what: str) -> dict[str, Any]:
    info = [
        f"{what} {i + 1} of {len(q)}" + ("" if s is None else f": score {float(s[i]):.4f}")
        for i in range(len(q))
    ]
    return {"q": q, "info": info}


def _sample_line(s: np.ndarray, i: int, best: int) -> str:
    mark = " (the best)" if i == best else ""
    return f"sample {i}: score {float(s[i]):.4f}{mark}; best {best}: {float(s[best]):.4f}"


def _node(m: str) -> str:
    return "m_" + "".join(c if c.isalnum() else "_" for c in m)


class _null:
    def __enter__(self) -> None:
        return None

    def __exit__(self, *exc: Any) -> None:
        return None


def _obstacle(scene: Any, name: str, o: Any) -> None:
    from mace import collision as col

    grey = (160, 160, 170)

    def wxyz(qxyzw: Any) -> tuple[float, float, float, float]:
        x, y, z, w = (float(v) for v in qxyzw)
        return (w, x, y, z)

    if isinstance(o, col.Box):
        scene.add_box(
            name,
            grey,
            tuple(float(v) for v in o.size),
            wxyz=wxyz(o.quat_xyzw),
            position=tuple(o.center),
            opacity=0.8,
        )
    elif isinstance(o, col.Sphere):
        scene.add_icosphere(name, float(o.radius), grey, position=tuple(o.center), opacity=0.8)
    elif isinstance(o, (col.Cylinder, col.Capsule)):
        extra = 2 * o.radius if isinstance(o, col.Capsule) else 0.0
        scene.add_cylinder(
            name,
            float(o.radius),
            float(o.length + extra),
            grey,
            wxyz=wxyz(o.quat_xyzw),
            position=tuple(o.center),
            opacity=0.8,
        )
    elif isinstance(o, (col.ConvexMesh, col.TriangleMesh)):
        if isinstance(o, col.TriangleMesh):
            v, f = o.vertices, o.faces
        else:
            import trimesh

            hull = trimesh.Trimesh(o.vertices).convex_hull
            v, f = hull.vertices, hull.faces
        scene.add_mesh_simple(
            name,
            np.asarray(v, np.float32),
            np.asarray(f, np.uint32),
            color=grey,
            wxyz=wxyz(o.quat_xyzw),
            position=tuple(o.position),
            opacity=0.8,
        )
    elif isinstance(o, col.PointCloud):
        scene.add_point_cloud(
            name, np.asarray(o.points, np.float32), grey, point_size=max(2 * float(o.radius), 0.005)
        )


def open_view(
    folder: str | Path, host: str = "127.0.0.1", port: int = 8080, *, warn: bool = True
) -> Viewer:
    """Read ``folder`` (:func:`load`) and start a :class:`Viewer` on ``host:port`` (``port``
    0: any free port). A ``host`` other than the loopback prints a warning to stderr: the
    page (and the folder's data) is then open to the network."""
    data = load(folder)
    if warn and host not in LOOPBACK:
        print(
            f"mace view: warning: listening on {host}, not the loopback: anyone who can reach "
            "this machine can open the page",
            file=sys.stderr,
            flush=True,
        )
    return Viewer(data, host=host, port=port)
