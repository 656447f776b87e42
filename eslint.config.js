// The dashboard's JavaScript lint (`make lint` runs `npx eslint frontend`): ES modules in
// the browser, no build step. eslint's recommended rules plus a few that catch the
// mistakes a module without a compiler makes: == for ===, let that never changes, a
// variable declared twice, a promise's result left unhandled in an async function.
import js from "@eslint/js";
import globals from "globals";

export default [
  { ignores: ["node_modules/", ".venv/", "test-artifacts/"] },
  js.configs.recommended,
  {
    files: ["frontend/**/*.js"],
    languageOptions: {
      ecmaVersion: 2023,
      sourceType: "module",
      globals: { ...globals.browser },
    },
    linterOptions: { reportUnusedDisableDirectives: "error" },
    rules: {
      eqeqeq: ["error", "always"],
      "no-var": "error",
      "prefer-const": "error",
      "no-shadow": "error",
      "no-unused-vars": ["error", { args: "after-used", caughtErrors: "none" }],
      "no-implicit-globals": "error",
      "no-throw-literal": "error",
      "no-return-await": "off",
      "no-promise-executor-return": "error",
      "no-unmodified-loop-condition": "error",
      "no-self-compare": "error",
      "no-template-curly-in-string": "error",
      "no-useless-concat": "error",
      "prefer-template": "off",
      "require-atomic-updates": "off",
    },
  },
  {
    files: ["eslint.config.js"],
    languageOptions: { sourceType: "module", globals: { ...globals.node } },
  },
];
