"""datagen: turns scanned (or synthetic) clothed humans into training shards for implicit-function models."""

__version__ = "0.1.0"
