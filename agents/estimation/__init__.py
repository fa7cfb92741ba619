"""The slave's on-board estimators (filters) behind one protocol."""
