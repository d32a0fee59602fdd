"""The maths: one file per algorithm box of the paper; nothing here imports Ray."""
