"""Patches: the mesh cut into compact pieces whose coefficients are predicted and coded
independently. :mod:`.partition` cuts (a geodesic bisection of the vertex graph that encoder and
decoder both run, FORMAT.md section 5; kernels in :mod:`._kernels`), :mod:`.coding` codes and
decodes one patch's blob of the current format version (and the whole mesh's connectivity and
vertex order, coded once)."""

from coddyac_batch.patches.coding import (
                     DecodedPatch,
                     PatchCoding,
                     code_connectivity,
                     compact_faces,
                     decode_patch,
                     mesh_patches,
                     owned_prediction,
                     patch_coding,
)
from coddyac_batch.patches.partition import Partition, bisection_cells, partition

__all__ = ["DecodedPatch", "Partition", "PatchCoding", "bisection_cells", "code_connectivity", "compact_faces",
           "decode_patch", "mesh_patches", "owned_prediction", "partition", "patch_coding"]
