// Swagger UI start-up (a file, not an inline script: the CSP has no 'unsafe-inline').
// The bearer token is typed into "Authorize"; Swagger UI keeps it in memory only.
window.ui = SwaggerUIBundle({
  url: "/openapi.json",
  dom_id: "#swagger-ui",
  deepLinking: false,
  presets: [SwaggerUIBundle.presets.apis],
  layout: "BaseLayout",
  validatorUrl: null,
});
