"""client-py test suite (run by scripts/test.sh)."""
