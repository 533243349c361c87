"""Command-line interface of pirem."""
import pirem  # noqa: F401  (first: one BLAS thread before numpy is imported, pirem/__init__.py)
