"""The preprocessor role: cleans each raw measurement before the chart sees it."""
