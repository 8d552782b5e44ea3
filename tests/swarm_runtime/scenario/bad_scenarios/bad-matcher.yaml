matcher: simple@1.5
