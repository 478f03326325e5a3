"""The dataset build: config, labels, balance, augment, split, plan, the Parquet writer."""
