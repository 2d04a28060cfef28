"""Image and file output: linear EXR (OpenEXR), sRGB PNG and reading (OpenImageIO)."""
