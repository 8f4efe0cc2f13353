"""reproductions: Fig. 4, Fig. 5, Table 2 and the claims report of Zheng & Wu (2021) from our planar model.

``plmr reproduce fig4|fig5|table2|all --preset smoke|quick|paper`` (see :mod:`plmr_cli.reproduce_cmd`)
runs :func:`reproductions.runner.reproduce`. Presets are TOML data (``presets/*.toml``) validated by
:class:`reproductions.preset.Preset`; trained policies are cached by a hash of their training config
(:mod:`reproductions.cache`) so Fig. 5 and Table 2 reuse what Fig. 4 trained; every figure is drawn
from the CSVs alone (:mod:`reproductions.plots`). CSV formats are described in docs/reproductions.md.
"""
