"""Step 5: quality metrics, pictures, the report file."""
