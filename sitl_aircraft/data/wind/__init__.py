"""The built-in stratospheric wind climatology (``climatology.npz``, made by :mod:`.derive`)."""
