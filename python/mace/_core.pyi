"""Type stubs of the Rust extension ``mace._core`` (checked by ``mypy.stubtest``)."""

import numpy as np
import numpy.typing as npt

__all__ = [
    "InputError",
    "_panic_for_tests",
    "__version__",
    "chamfer_k",
    "finger_contacts",
    "finger_contacts_mesh",
    "knn",
    "num_threads",
    "simd_level",
]

__version__: str

class InputError(ValueError):
    """Bad input to a mace function; the message names the argument and what was expected."""

def chamfer_k(
    samples: npt.NDArray[np.floating],
    target: npt.NDArray[np.floating],
    k: int,
    one_sided: bool,
    sample_mask: npt.NDArray[np.bool_] | None = None,
) -> npt.NDArray[np.floating]: ...
def knn(
    query: npt.NDArray[np.floating],
    reference: npt.NDArray[np.floating],
    k: int,
) -> npt.NDArray[np.int64]: ...
def simd_level() -> str: ...
def num_threads() -> int: ...
def finger_contacts(
    samples: npt.NDArray[np.floating],
    directions: npt.NDArray[np.floating],
    radius: float,
) -> tuple[npt.NDArray[np.floating], npt.NDArray[np.floating], npt.NDArray[np.bool_]]: ...
def finger_contacts_mesh(
    vertices: npt.NDArray[np.floating],
    faces: npt.NDArray[np.uint32],
    directions: npt.NDArray[np.floating],
    radius: float,
    rays: int,
) -> tuple[npt.NDArray[np.floating], npt.NDArray[np.floating], npt.NDArray[np.bool_]]: ...
def _panic_for_tests() -> None:
    """Test hook: panics inside the Rust core; must raise RuntimeError, never crash."""
