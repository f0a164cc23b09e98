"""Services: the application's logic and transactions; routers only parse and respond."""
