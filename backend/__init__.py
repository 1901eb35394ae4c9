"""The ground station."""

import logging

# Alembic narrates every step (even its imports) at INFO; the ground station's log is for operators.
logging.getLogger("alembic").setLevel(logging.WARNING)
