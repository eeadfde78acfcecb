"""Step 1: is the pose manipulating? Features (Rust) and the C-SVM."""
