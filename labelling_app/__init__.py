"""labelling_app."""
