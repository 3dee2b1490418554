"""Archives of the basis codecs and predictors the default and paper profiles leave out, for the
JavaScript decoder's tests: ``coddyac compress`` with the "paper" profile redefined for the run
(the header's ``profile`` is informative; its ``basis_codec``, ``mean`` and ``predictor`` say how
to decode).

    python web/tools/codec_variants.py IN.npz OUT.zarr CODEC MEAN PREDICTOR [compress options...]

CODEC is float32, float64 or quantized; MEAN 0 or 1.
"""

from __future__ import annotations

import sys


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    source, out, codec, mean, predictor, *rest = argv
    from coddyac_batch.codec import settings

    settings.PROFILES["paper"] = settings.Profile("paper", subtract_mean=mean == "1", basis_codec=codec,
                                                  predictor=predictor)
    from pipelines.cli import main as cli
    return cli(["compress", source, out, "--profile", "paper", "--quiet", "--overwrite", *rest])


if __name__ == "__main__":
    sys.exit(main())
