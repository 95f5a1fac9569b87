"""Results on disk: atomic writes, folder locks, Parquet tables, manifests and their readers."""
