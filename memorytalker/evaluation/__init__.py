"""The paper's metrics and the evaluation table."""
