"""The base layer every stage uses: camera convention, errors, atomic writes, encoders, config parser,
seeding, subject ids, progress bar and command-line helpers. It imports no stage."""
