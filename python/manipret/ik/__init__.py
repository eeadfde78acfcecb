"""Step 4: the prioritised IK and the push-out from furniture."""
