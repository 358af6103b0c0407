"""``mace train shapes --data DIR``: a point-cloud VAE prior from a folder of one's own objects.

The folder is read and prepared by :func:`mace.data.folder.prepare_shapes` (meshes sampled
on their surface, clouds resampled, every object centred and scaled, a held-out split by file,
broken files skipped and listed); the VAE — the paper's architecture and losses — is trained by
the same trainer as the shipped priors (:func:`mace.training.vae.train_vae`: z-rotation
augmentation, progress, checkpoints every ``checkpoint_every_s``, ``--resume``, the held-out
reconstruction Chamfer at the end).

A run's folder ``OUT`` holds:

- ``prepared/shapes.npz`` + ``prepared/shapes.json``: the prepared clouds, each object's
  centre and radius (file units), the split, each file's SHA-256 and the skipped files (a
  resume reads them instead of the folder);
- ``checkpoint.pt``, ``history.json``;
- ``summary.json``: iterations, time, final loss, the held-out Chamfer (prior units, and file
  units for ``scale="dataset"``), the skipped files with their reasons, the convention;
- ``shapes.pt``: the prior, ``mace-pointcloud-vae/2`` weights (read with
  ``torch.load(weights_only=True)``), whose ``metadata["convention"]`` is the data convention
  (:mod:`mace.data.folder`: axes, centre, scale, points, the digest of the training set's
  file list, contents and split). ``mace.priors.load("OUT/shapes.pt")`` loads it, and
  ``mace demo|eval|infer completion|grasp --prior OUT/shapes.pt`` use it.

Defaults: the completion domain's settings (latent 128, σ_z 1, β_rec 1, β_KL 0.1, Adam 2e-4,
batch 64, rotations about z in [−π, π], 256 encoder points per step); the grasping domain's are
``--sigma-z 0.2 --beta-rec 50 --beta-kl 1 --lr 5e-4 --rotation 0.785 --kl-warmup 300
--encoder-norm batch``.
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import torch

from mace import _validate as v
from mace.data import folder as shape_folder
from mace.training.vae import TrainConfig, TrainResult, train_vae, vae_summary

__all__ = ["SHAPES", "ShapesConfig", "ShapesResult", "shapes_summary", "train_shapes"]

#: Iterations of ``mace train shapes`` by default.
SHAPES_ITERATIONS = 8000

#: The fields that say how the folder was prepared (a resume must match them).
_PREP_FIELDS = ("points", "seed", "heldout_fraction", "axes", "scale", "metres_per_unit")


@dataclass
class ShapesConfig(TrainConfig):
    """Settings of :func:`train_shapes` (``mace train shapes``; see the module doc): those of
    :class:`mace.training.TrainConfig` (the defaults are the completion prior's, but
    ``iterations`` is :data:`SHAPES_ITERATIONS`; ``n_train`` and ``n_heldout`` are set from
    the folder), and:

    Attributes:
        data: the folder of meshes / point clouds (searched recursively).
        heldout_fraction: files held out (by file, seeded), in [0, 1).
        axes: ``"z-up"`` (the files' axes) or ``"y-up"`` (turned to z-up).
        scale: ``"dataset"`` (one scale for all: relative sizes kept) or ``"object"``.
        metres_per_unit: the files' unit in metres (recorded in the convention).
        max_files: the most shape files the folder may hold.
        max_file_mb: larger files are skipped (MiB).
        encoder_norm: ``"none"`` or ``"batch"`` (BatchNorm in the encoder: the grasping
            prior's setting).
    """

    #: Fields of :class:`~mace.training.TrainConfig` that are not options of ``mace train
    #: shapes`` (the folder gives them, or they belong to the CVAE baseline).
    CLI_HIDDEN: ClassVar[frozenset[str]] = frozenset(
        {"dataset", "n_train", "n_heldout", "conditional", "fingers", "radius"}
    )

    dataset: str = "folder"
    n_train: int = 1
    n_heldout: int = 0
    iterations: int = SHAPES_ITERATIONS
    data: str = ""
    heldout_fraction: float = 0.1
    axes: str = "z-up"
    scale: str = "dataset"
    metres_per_unit: float = 1.0
    max_files: int = shape_folder.MAX_FILES
    max_file_mb: int = shape_folder.MAX_FILE_BYTES >> 20
    encoder_norm: str = "none"

    def validate(self) -> None:
        """Raise :class:`~mace.InputError` on a setting that cannot work (naming it)."""
        if not isinstance(self.data, (str, os.PathLike)) or not Path(self.data).is_dir():
            raise v.fail("data", "a folder of meshes or point clouds", self.data)
        v.real_in("heldout_fraction", self.heldout_fraction, 0.0, 1.0, hi_open=True)
        v.choice("axes", self.axes, shape_folder.AXES)
        v.choice("scale", self.scale, shape_folder.SCALES)
        v.choice("encoder_norm", self.encoder_norm, ("none", "batch"))
        v.choice("dataset", self.dataset, ("folder",))
        v.choice("conditional", self.conditional, (False,))
        v.positive_real("metres_per_unit", self.metres_per_unit)
        v.positive_int("max_files", self.max_files)
        v.positive_int("max_file_mb", self.max_file_mb)
        if not isinstance(self.model, dict):
            raise v.fail("model", "a dict of PointCloudVAE arguments", self.model)
        super().validate()

    def train_config(self, n_train: int, n_heldout: int) -> TrainConfig:
        """The :class:`mace.training.TrainConfig` of the run."""
        model = dict(self.model)
        if self.encoder_norm != "none":
            model.setdefault("encoder_norm", self.encoder_norm)
        names = [f.name for f in dataclasses.fields(TrainConfig)]
        own: dict[str, Any] = {k: getattr(self, k) for k in names}
        own.update(n_train=n_train, n_heldout=n_heldout, model=model)
        return TrainConfig(**own)


#: ``mace train shapes``' defaults.
SHAPES = ShapesConfig()


@dataclass
class ShapesResult(TrainResult):
    """A :class:`mace.training.TrainResult` with the prepared set.

    Attributes:
        shapes: the :class:`mace.data.folder.ShapeSet` trained on (clouds, split, skipped
            files, convention).
    """

    shapes: shape_folder.ShapeSet | None = None

    @property
    def skipped(self) -> list[shape_folder.SkippedFile]:
        """The files of the folder that were not used, with the reason."""
        return [] if self.shapes is None else list(self.shapes.skipped)


def _listing(root: Path, files: list[str]) -> list[str]:
    out = []
    for rel in files:
        try:
            size = os.stat(root / rel).st_size
        except OSError:
            size = -1
        out.append(f"{rel}\t{size}")
    return out


def train_shapes(
    config: ShapesConfig | None = None,
    out_dir: str | os.PathLike[str] | None = None,
    *,
    resume: bool = False,
    progress: bool = True,
    log: Any = None,
) -> ShapesResult:
    """Prepare ``config.data`` and train a point-cloud VAE prior on it (see the module doc).

    Args:
        config: the settings (``config.data`` is required).
        out_dir: the run's folder (None: nothing written, no cache, no export).
        resume: continue from ``out_dir`` (its prepared data and checkpoint), which must have
            been made with the same settings from the same files.
        progress: progress bars.
        log: where plain-text lines go (default: ``tqdm.write``); skipped files are among them.

    Returns:
        A :class:`ShapesResult`; the export is ``out_dir/shapes.pt``.

    Raises:
        InputError: a bad setting, a folder without readable training shapes, or a resume
            from a run of other settings or files.
    """
    from tqdm.auto import tqdm

    config = dataclasses.replace(config) if config is not None else ShapesConfig()
    config.validate()
    say = log if log is not None else tqdm.write
    root = Path(config.data)
    out = None if out_dir is None else Path(out_dir)
    exclude = [] if out is None else [out]
    max_bytes = int(config.max_file_mb) << 20
    found, unread = shape_folder.list_shape_files(
        root, max_files=config.max_files, max_file_bytes=max_bytes, exclude=exclude
    )
    listing = _listing(root, sorted([*found, *(s.path for s in unread)]))
    params = {k: getattr(config, k) for k in _PREP_FIELDS}
    params["data"] = str(root.resolve())
    shapes = None
    cache = None if out is None else out / "prepared"
    if resume and cache is not None:
        shapes = shape_folder.load_cache(cache, params, listing)
        if shapes is not None:
            say(f"prepared data read from {cache} ({len(shapes.files)} shapes)")
            for s in shapes.skipped:
                say(f"skipped {s}")
    if shapes is None:
        shapes = shape_folder.prepare_shapes(
            root,
            **{k: getattr(config, k) for k in _PREP_FIELDS},
            max_files=config.max_files,
            max_file_bytes=max_bytes,
            exclude=exclude,
            progress=progress,
            say=say,
        )
        if cache is not None:
            shape_folder.save_cache(shapes, cache, params, listing)
    train = torch.from_numpy(shapes.part("train"))
    held = torch.from_numpy(shapes.part("heldout"))
    tconfig = config.train_config(n_train=len(train), n_heldout=len(held))
    convention = dict(shapes.convention, rotation_augmentation=config.rotation)
    skipped = [{"path": s.path, "reason": s.reason} for s in shapes.skipped]
    if shapes.skipped:
        say(f"{len(shapes.skipped)} file(s) skipped (listed in summary.json)")
    summary: dict[str, Any] = {
        "data": str(root),
        "files": {"train": len(train), "heldout": len(held), "skipped": len(skipped)},
        "skipped": skipped,
        "convention": convention,
        "shapes_config": dataclasses.asdict(config),
    }
    # the held-out Chamfer in file units: summary.json gets it below (scale 'dataset' only)
    result = train_vae(
        tconfig,
        out,
        resume=resume,
        progress=progress,
        data=train,
        heldout=held,
        export_name="shapes.pt" if out is not None else None,
        log=say,
        metadata={"convention": convention, "data": root.resolve().name},
        summary=summary,
    )
    if out is not None and result.heldout_chamfer is not None:
        unit = convention.get("scale_file_units")
        if unit is not None:
            import json

            path = out / "summary.json"
            doc = json.loads(path.read_text())
            doc["heldout_chamfer_file_units"] = result.heldout_chamfer * unit * unit
            path.write_text(json.dumps(doc, indent=2))
    return ShapesResult(**{f.name: getattr(result, f.name) for f in dataclasses.fields(result)},
                        shapes=shapes)  # fmt: skip


def shapes_summary(result: Any) -> str:
    """The closing line of ``mace train shapes``."""
    skipped = len(getattr(result, "skipped", []))
    return f"{vae_summary(result)}, {skipped} file(s) skipped"


#: ``mace train shapes``' short and long help.
HELP = "train a point-cloud VAE prior on your own folder of meshes or point clouds"
DESCRIPTION = (
    "Train a point-cloud VAE prior (the paper's architecture and losses, the shipped "
    "priors' trainer) on a folder of meshes (.obj .off .stl .ply .glb) or point clouds "
    "(.ply .pcd .npy .xyz), searched recursively: surface sampling, centring and "
    "scaling (see docs/objects.md), a held-out split by file, z-rotation augmentation; "
    "broken files are skipped and listed. Defaults: the completion prior's settings."
)
