"""The data model: scenarios, path geometry and motions, plan files."""
