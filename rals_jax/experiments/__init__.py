"""The paper's experiments: sweep files, reproduce, claims, model studies, figures."""
