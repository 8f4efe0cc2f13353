"""``python -m plmr_cli`` runs the ``plmr`` command line."""
from plmr_cli.main import entry

entry()
