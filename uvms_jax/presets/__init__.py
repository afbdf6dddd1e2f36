"""The built-in models (TOML, the preset format of docs/formats.md#model): phoenix_smart3s, romeo_maris, bluerov2_heavy_alpha5."""
