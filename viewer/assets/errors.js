// The page's own record of script errors, started before anything else runs: tests and users read
// window.mvhrErrors (and the status line shows the first one).
window.mvhrErrors = [];
window.addEventListener("error", function (e) {
  window.mvhrErrors.push(String(e.message || e));
});
window.addEventListener("unhandledrejection", function (e) {
  window.mvhrErrors.push("unhandled rejection: " + String(e.reason));
});
(function () {
  var original = console.error;
  console.error = function () {
    window.mvhrErrors.push(Array.prototype.join.call(arguments, " "));
    original.apply(console, arguments);
  };
})();
