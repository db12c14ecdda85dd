"""Goal relabellers (HER), composable with any buffer."""
