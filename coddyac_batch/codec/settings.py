"""Compression settings and the two profiles."""

from __future__ import annotations

from dataclasses import dataclass

from coddyac_batch.codec.segments import DEFAULT_SEGMENT_FRAMES, SHORTEST_SEGMENT


@dataclass(frozen=True)
class Profile:
    """What a profile fixes about the method.

    Attributes
    ----------
    name : str
    subtract_mean : bool -- centre the trajectories on the mean trajectory before the PCA
    basis_codec : str -- how the basis is stored ("float64", "float32" or "quantized")
    predictor : str -- "parallelogram" (one per new vertex, the paper), "multi-parallelogram"
        (their average) or "weighted-parallelogram" (their adaptive weighting)
    cell_bases : bool -- weigh a basis per region of the mesh (cells of the patches' bisection)
        against one basis for all, where the rate control can measure each (format version 7)
    """

    name: str
    subtract_mean: bool
    basis_codec: str
    predictor: str
    cell_bases: bool = False


PROFILES = {
    # Exactly the paper: no mean subtraction, 64-bit basis, one parallelogram per C operation.
    "paper": Profile("paper", subtract_mean=False, basis_codec="float64", predictor="parallelogram"),
    # Measurably better at equal error: centred PCA, the basis and mean quantized and coded along
    # time with the coefficients refitted to them, every available parallelogram, weighed by how
    # well it predicted the vertex's earlier coefficients; parts that move differently may get
    # bases of their own.
    "default": Profile("default", subtract_mean=True, basis_codec="quantized",
                       predictor="weighted-parallelogram", cell_bases=True),
}


#: Vertices from which the mesh is coded as standalone patches (format version 11): below, the
#: whole mesh's connectivity fits in memory and codes in fewer bits (BENCHMARKS.md, "Scale").
PATCH_MESHES_FROM = 1 << 21


@dataclass(frozen=True)
class Settings:
    """What the user asked for.

    Attributes
    ----------
    profile : str
    target_kg : float -- upper bound on the achieved KG error when basis/step are chosen
        (unless ``target_bpvf`` is given)
    target_bpvf : float | None -- instead of a KG target: the smallest error whose whole archive
        takes at most this many bits per vertex per frame
    max_error : float | None -- besides the KG target: no decoded vertex of any frame farther
        than this from its original (input units)
    basis_size : int | None -- N, or None to choose it
    step : float | None -- quantization step q in coordinate units, or None to choose it
    read_vertices : int -- vertices each task reads at a time (the Gram reduction and projection
        chunks; ``--read-vertices``); the same value gives the same archive bytes whatever the
        scheduler
    patch_vertices : int -- most vertices per independently coded patch of the archive
        (``--patch-vertices``; the header's ``chunk_vertices``)
    max_cells : int -- most regions of the mesh with a basis of their own that the encoder
        weighs (``--max-cells``; 1: one basis, as before format version 7)
    segment_frames : int -- most frames of a temporal segment (``--segment-frames``): a longer
        sequence is cut into segments, each with a basis of its own (format version 8)
    patch_meshes_from : int | None -- from this many vertices, a sequence of triangles in one
        segment is coded as standalone patches (format version 11): each patch codes its own
        mesh, and no process holds the whole mesh's faces (None: never)
    any_order : bool -- number the vertices in the order the traversal decodes them instead of
        the input's (``--any-order``): the bits that restore the input's order are saved, and
        the decoded mesh's faces are renumbered alike (format versions 12 to 15)
    """

    profile: str = "default"
    target_kg: float = 0.5
    target_bpvf: float | None = None
    max_error: float | None = None
    basis_size: int | None = None
    step: float | None = None
    read_vertices: int = 8192
    patch_vertices: int = 65536
    max_cells: int = 16
    segment_frames: int = DEFAULT_SEGMENT_FRAMES
    patch_meshes_from: int | None = PATCH_MESHES_FROM
    any_order: bool = False

    def __post_init__(self):
        if self.profile not in PROFILES:
            raise ValueError(f"unknown profile {self.profile!r} (choose from {sorted(PROFILES)})")
        if not (self.target_kg > 0):
            raise ValueError(f"target KG must be positive, got {self.target_kg}")
        if self.target_bpvf is not None and not (0 < self.target_bpvf < float("inf")):
            raise ValueError(f"target bpvf must be positive, got {self.target_bpvf}")
        if self.max_error is not None and not (0 < self.max_error < float("inf")):
            raise ValueError(f"max error must be positive, got {self.max_error}")
        if self.target_bpvf is not None and (self.max_error is not None or self.step is not None):
            raise ValueError("a bpvf target leaves the error to the rate: it takes neither a max error nor a "
                             "fixed step")
        if self.max_error is not None and self.step is not None:
            raise ValueError("a max error needs the step chosen for it: it takes no fixed step")
        if self.basis_size is not None and self.basis_size < 1:
            raise ValueError(f"basis size must be at least 1, got {self.basis_size}")
        if self.step is not None and not (self.step > 0):
            raise ValueError(f"step must be positive, got {self.step}")
        if self.patch_meshes_from is not None and self.patch_meshes_from < 1:
            raise ValueError(f"patch_meshes_from must be at least 1, got {self.patch_meshes_from}")
        if self.read_vertices < 1 or self.patch_vertices < 1 or self.max_cells < 1:
            raise ValueError("read_vertices, patch_vertices and max_cells must be at least 1")
        if self.segment_frames < SHORTEST_SEGMENT:
            raise ValueError(f"segment frames must be at least {SHORTEST_SEGMENT}, got {self.segment_frames}")

    def target(self) -> dict:
        """What was asked, as the archive's header records it: {"kg": K} or {"bpvf": R}, with
        "max_error", "basis_size" and "step" when given."""
        asked = {"bpvf": self.target_bpvf} if self.target_bpvf is not None else {"kg": self.target_kg}
        extra = {"max_error": self.max_error, "basis_size": self.basis_size, "step": self.step}
        return {**asked, **{k: v for k, v in extra.items() if v is not None}}


#: ``coddyac evaluate``: the KG targets swept by default, and the peers it can measure beside them
#: (here, not in the evaluation stage, so that the command line names them without importing it).
EVALUATE_KG = (2.0, 1.0, 0.5, 0.3, 0.15)
EVALUATE_PEERS = ("draco", "zstd", "gltfpack", "paper")
