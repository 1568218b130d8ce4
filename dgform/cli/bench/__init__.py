"""Every ``dgform bench`` benchmark: each measures what it compares in the same run and reports the ratio
or rate with the load average (the machines these run on are shared)."""
