"""sesdf: a light SeSDF trainer (CVPR 2023) that trains on datagen shards, reconstructs and evaluates meshes."""

__version__ = "0.1.0"
