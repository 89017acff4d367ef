"""Importers and exporters of data realim did not make (docs/interop.md): one module per source.

`tracks`: path-only trajectory files (ETH/UCY-style, lab and mall tracking) with an optional map;
`authors`: the authors' preprocessed npz (Jiang et al. 2024), written from a realim dataset and read back.
"""

__all__ = ["authors", "gta_im", "provenance", "tracks"]
