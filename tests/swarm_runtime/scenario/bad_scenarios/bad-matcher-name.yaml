matcher: greedy
