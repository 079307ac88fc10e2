"""The operator's side of the link: operator client, monitor, views, requests, UDP bridge."""
