"""Recordings as the dataset stage reads them: MCAP files to frame and state tables."""
