"""HARP storage: ORM models, migrations, metrics and exports."""
