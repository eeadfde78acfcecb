"""The method's steps strung together: retarget() and its options."""
