"""The command-line entry points (thin: parsing and printing; the work is in the library)."""
