"""Data that ships with the product (derived once from public sources; see each folder)."""
