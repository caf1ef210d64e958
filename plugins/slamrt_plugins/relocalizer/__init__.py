"""The relocalizer role: the current map localized globally in earlier, unmerged maps."""
