"""Shards: atomic, checksummed, resumable on-disk training records, with a manifest and a reader."""
