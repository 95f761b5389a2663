"""LIBERO scenes for uvt (placeholder, filled below)."""
