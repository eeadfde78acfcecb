"""Step 3: source-to-target correspondence and relationship descriptors."""
